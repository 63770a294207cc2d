"""The posture problem: objective (2.7.1, 2.17), constraint (2.7.2), the KKT system (2.9).

    min_Θ f(Θ) = Σ_i W_S,i (θ_i − θ0_i)²        (2.17; W_S = 1 gives 2.7.1)
    s.t.  g(Θ) = ‖T − P(Θ)‖² − l0² = 0          (2.7.2)

or, for the energy objective of §2.3, f = w_D·(2.17) + w_E·E_T/E_unit with E_T
of :mod:`reach_jax.energy` (:func:`total_objective`).

Units: θ1 in metres, θ2 and θ3 in radians, so f mixes m² and rad²; W_S
(1/m², 1/rad²) is how a user normalises it (docs/derivations.md#eq-217-units-and-weights). g is in m².

Sign convention for λ: this module follows eq. 2.9.1, h_i = ∂f/∂θ_i − λ ∂g/∂θ_i
(eq. 2.8.2 has +λ; Θ* is the same, only λ changes sign: docs/derivations.md#eq-29-sign-of-the-multiplier).

The solver's hot loop uses the ``*_terms`` functions, which take and return
Python lists of scalars so that under ``vmap`` they become fused elementwise
arithmetic; the array functions below them are the readable public forms.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from reach_jax import energy as _energy
from reach_jax._util.linalg import keep, sincos
from reach_jax.kinematics import shoulder_position
from reach_jax.robot import Hand, HumanoidModel


def shoulder_terms(theta, d12, lb, theta01, one=None):
    """P(Θ) of eq. 2.6 with its first and second derivatives, closed form.

    Args:
        theta: list (θ1, θ2, θ3) of scalars.
        d12, lb, theta01: scalars (signed d12 for the hand in use).
        one: optional runtime 1 for :func:`reach_jax._util.linalg.keep` (speed only).

    Returns:
        ``(P, dP, d2P)``: P as a list of 3; dP[i] = ∂P/∂θ_i (list of 3);
        d2P[(i, j)] = ∂²P/∂θ_i∂θ_j for the non-zero pairs (θ1 enters linearly).
    """
    _, t2, t3 = theta
    (s2, c2), (s3, c3) = sincos(t2), sincos(t3)
    if one is not None:
        s2, c2, s3, c3 = keep((s2, c2, s3, c3), one)
    zero = jnp.zeros_like(t2)
    P = [lb * s2 - d12 * c2 * s3, d12 * c3, theta[0] + theta01 + lb * c2 + d12 * s2 * s3]
    dP = [
        [zero, zero, zero + 1.0],
        [lb * c2 + d12 * s2 * s3, zero, -lb * s2 + d12 * c2 * s3],
        [-d12 * c2 * c3, -d12 * s3, d12 * s2 * c3],
    ]
    d2P = {
        (1, 1): [-lb * s2 + d12 * c2 * s3, zero, -lb * c2 - d12 * s2 * s3],
        (1, 2): [d12 * s2 * c3, zero, d12 * c2 * c3],
        (2, 2): [d12 * c2 * s3, -d12 * c3, -d12 * s2 * s3],
    }
    return P, dP, d2P


def constraint_terms(theta, target, l0, d12, lb, theta01, one=None):
    """g (2.7.2), ∇g (list of 3) and ∇²g (3×3 lists) in closed form.

    g = ‖r‖² − l0² with r = T − P, so ∇g_i = −2 r·∂_iP and
    ∇²g_ij = 2 ∂_iP·∂_jP − 2 r·∂_i∂_jP.
    """
    P, dP, d2P = shoulder_terms(theta, d12, lb, theta01, one)
    r = [target[k] - P[k] for k in range(3)]

    def dot(a, b):
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]

    g = dot(r, r) - l0 * l0
    grad = [-2.0 * dot(r, dP[i]) for i in range(3)]
    hess = [[None] * 3 for _ in range(3)]
    for i in range(3):
        for j in range(i, 3):
            v = 2.0 * dot(dP[i], dP[j])
            if (i, j) in d2P:
                v = v - 2.0 * dot(r, d2P[(i, j)])
            hess[i][j] = hess[j][i] = v
    return g, grad, hess


# ----------------------------------------------------------------------------- array forms


def objective(theta: jax.Array, theta0: jax.Array, weights: jax.Array) -> jax.Array:
    """f(Θ) = Σ W_S,i (θ_i − θ0_i)² (eq. 2.17; eq. 2.7.1 when ``weights`` = 1). Scalar."""
    return jnp.sum(weights * (theta - theta0) ** 2)


def constraint(theta: jax.Array, target: jax.Array, l0: jax.Array, robot: HumanoidModel, hand: Hand = "right"):
    """g(Θ) = ‖T − P(Θ)‖² − l0² (eq. 2.7.2), metres². ``theta`` (3,), ``target`` (3,)."""
    r = target - shoulder_position(theta, robot, hand)
    return jnp.sum(r * r) - l0**2


def kkt_rows(Q, active, data, hands: tuple[str, ...], objective_spec) -> jax.Array:
    """h(Q) of eq. 2.9 with an active set: (3 + m,), the one array form of the KKT system.

    Rows: θ_i − bound_i where pelvis bound i is active, else ∂f/∂θ_i − Σ_j λ_j ∂g_j/∂θ_i (2.9.1); then
    g_j (2.9.2) for each of the m hands. The solver's loop computes the same conditions in its scaled,
    scalar form (:func:`reach_jax.solver.lm_pelvis`), and :mod:`reach_jax.implicit` differentiates these rows.

    Args:
        Q: (3 + m,) = (θ1, θ2, θ3, λ_1..λ_m).
        active: (3,) int: −1 lower bound, +1 upper bound, 0 free.
        data: ``(targets (m, 3), l0s (m,), theta0 (3,), weights (3,), payload, robot)``.
        hands: the m hands, in the order of ``targets``.
        objective_spec: ``(w_disp, w_energy, EnergyOptions or None)``: f of :func:`total_objective`.
    """
    targets, l0s, theta0, weights, payload, robot = data
    w_disp, w_energy, eopt = objective_spec
    theta, lam = Q[:3], Q[3:]
    grad_f = jax.grad(total_objective)(theta, targets, theta0, weights, payload, robot, hands, w_disp, w_energy, eopt)
    gs, dgs = [], []
    for j, hand in enumerate(hands):
        g, dg, _ = constraint_terms(list(theta), list(targets[j]), l0s[j], robot.d12_signed(hand), robot.lb,
                                    robot.theta01)  # fmt: skip
        gs.append(g)
        dgs.append(jnp.stack(dg))
    stat = grad_f - sum(lam[j] * dgs[j] for j in range(len(hands)))
    bound = jnp.where(active > 0, robot.theta_max, robot.theta_min).astype(theta.dtype)
    rows = jnp.where(active != 0, theta - bound, stat)
    return jnp.concatenate([rows, jnp.stack(gs)])


def kkt_residual(
    Q: jax.Array,
    target: jax.Array,
    l0: jax.Array,
    theta0: jax.Array,
    weights: jax.Array,
    robot: HumanoidModel,
    hand: Hand = "right",
) -> jax.Array:
    """h(Q) of eq. 2.9 for Q = (θ1, θ2, θ3, λ): (4,) = (∇f − λ∇g, g), one hand, the displacement objective
    (2.17), no bound active: :func:`kkt_rows` for that case."""
    data = (jnp.asarray(target)[None], jnp.reshape(l0, (1,)), jnp.asarray(theta0), jnp.asarray(weights), 0.0, robot)
    return kkt_rows(Q, jnp.zeros(3, jnp.int8), data, (hand,), (1.0, 0.0, None))


def energy_of_posture(theta, targets, theta0, payload, robot: HumanoidModel, hands, energy_options) -> jax.Array:
    """E_T (J, or N²·s for "squared") of posture Θ (3,) reaching ``targets`` (m, 3) from Θ0 (§2.3, eq. 2.13–2.15)."""
    d12s = jnp.stack([robot.d12_signed(h) for h in hands]).astype(theta.dtype)
    return _energy.posture_energy(theta, targets, theta0, payload, robot, d12s, energy_options)


def energy_term(theta, targets, theta0, payload, robot: HumanoidModel, hands, energy_options) -> jax.Array:
    """E_T/E_unit (dimensionless): :func:`energy_of_posture` in the solver's unit (:meth:`EnergyOptions.scale`)."""
    e = energy_of_posture(theta, targets, theta0, payload, robot, hands, energy_options)
    return e / energy_options.scale(robot)


@functools.partial(jax.jit, static_argnames=("hand", "energy_options"))
def energies_of_postures(thetas, targets, theta0, payload, robot: HumanoidModel, hand, energy_options) -> jax.Array:
    """(N,) :func:`energy_of_posture` of postures ``thetas`` (N, 3) reaching ``targets`` (N, 3), one hand each.

    ``theta0`` (3,) and ``payload`` (kg) are shared by all lanes.
    """

    def one(theta, target):
        return energy_of_posture(theta, target[None], theta0, payload, robot, (hand,), energy_options)

    return jax.vmap(one)(thetas, targets)


def total_objective(
    theta, targets, theta0, weights, payload, robot: HumanoidModel, hands, w_disp, w_energy, energy_options
) -> jax.Array:
    """f(Θ) = w_D·Σ W_S,i (θ_i − θ0_i)² + w_E·E_T/E_unit: the solver's objective in array form. Scalar."""
    f = w_disp * objective(theta, theta0, weights)
    if w_energy:
        f = f + w_energy * energy_term(theta, targets, theta0, payload, robot, hands, energy_options)
    return f
