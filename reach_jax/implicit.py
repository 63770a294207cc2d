"""Exact derivatives of the selected posture by implicit differentiation of the KKT system (eq. 2.9).

At a solution Q* = (Θ*, λ*) with active set A, the rows

    h_i = θ_i − bound_i                       for i ∈ A (an active pelvis bound)
    h_i = ∂f/∂θ_i − Σ_j λ_j ∂g_j/∂θ_i         otherwise (2.9.1)
    h_{3+j} = g_j = ‖T_j − P_j(Θ)‖² − l0_j²   (2.9.2)

vanish, and the implicit function theorem gives, for any input p (targets,
l0, Θ0, W_S, payload, robot parameters),

    ∂h/∂Q · dQ* = −∂h/∂p · dp.

:func:`attach` carries this rule as a ``jax.custom_jvp`` on the (stopped)
solution, so ``jax.jvp``, ``jax.grad`` and ``jax.vmap`` of the solver see one
small linear solve instead of the LM iterations. An active bound has
dθ_i = d bound_i (zero unless the bound itself is differentiated). Lanes whose
status is not a valid answer get zero tangents, never NaN.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from reach_jax.posture import constraint, total_objective
from reach_jax.status import Status


def kkt_rows(Q, active, data, hands: tuple[str, ...], objective_spec) -> jax.Array:
    """h(Q) with the active set (module docstring): (3 + m,).

    Args:
        Q: (3 + m,) = (θ1, θ2, θ3, λ_1..λ_m).
        active: (3,) int: −1 lower bound, +1 upper bound, 0 free.
        data: ``(targets (m, 3), l0s (m,), theta0 (3,), weights (3,), payload, robot)``.
        objective_spec: ``(w_disp, w_energy, EnergyOptions)``.
    """
    targets, l0s, theta0, weights, payload, robot = data
    w_disp, w_energy, eopt = objective_spec
    theta, lam = Q[:3], Q[3:]
    grad_f = jax.grad(total_objective)(theta, targets, theta0, weights, payload, robot, hands, w_disp, w_energy, eopt)
    gs, dgs = [], []
    for j, hand in enumerate(hands):
        g, dg = jax.value_and_grad(constraint)(theta, targets[j], l0s[j], robot, hand)
        gs.append(g)
        dgs.append(dg)
    stat = grad_f - sum(lam[j] * dgs[j] for j in range(len(hands)))
    bound = jnp.where(active > 0, robot.theta_max, robot.theta_min).astype(theta.dtype)
    rows = jnp.where(active != 0, theta - bound, stat)
    return jnp.concatenate([rows, jnp.stack(gs)])


def _attach_jvp_impl(primals, tangents, hands, objective_spec):
    Q, active, ok, data = primals
    _, _, _, ddata = tangents

    def rows(q, d):
        return kkt_rows(q, active, d, hands, objective_spec)

    A = jax.jacfwd(rows, argnums=0)(Q, data)
    _, b = jax.jvp(lambda d: rows(Q, d), (data,), (ddata,))
    n = Q.shape[0]
    A = jnp.where(ok, A, jnp.eye(n, dtype=Q.dtype))
    dQ = jnp.linalg.solve(A, -jnp.where(ok, b, 0.0))
    return Q, jnp.where(ok, dQ, 0.0)


def attach(Q, active, status, data, hands: tuple[str, ...], objective_spec) -> jax.Array:
    """Return Q unchanged, with the implicit-function-theorem derivative w.r.t. ``data``.

    Args:
        Q: (3 + m,) the solution (its own tangent is ignored: pass it through
            ``lax.stop_gradient``).
        active: (3,) int8 active set. status: int32 :class:`Status` of the lane.
        data: as in :func:`kkt_rows`; its tangents drive dQ.
    """
    ok = Status.is_ok_jax(status)
    return _attach_fn(hands, objective_spec)(Q, active, ok, data)


_CACHE: dict = {}


def _attach_fn(hands, objective_spec):
    """A custom_jvp closure per static (hands, objective spec): hashable statics, not traced args."""
    key = (hands, objective_spec)
    if key not in _CACHE:

        @jax.custom_jvp
        def fn(Q, active, ok, data):
            return Q

        @fn.defjvp
        def _(primals, tangents):
            return _attach_jvp_impl(primals, tangents, hands, objective_spec)

        _CACHE[key] = fn
    return _CACHE[key]
