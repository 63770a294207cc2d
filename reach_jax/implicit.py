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

from reach_jax.posture import kkt_rows
from reach_jax.status import Status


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
        data: as in :func:`reach_jax.posture.kkt_rows`; its tangents drive dQ.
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
