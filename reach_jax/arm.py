"""Arm inverse kinematics with manipulability ascent over the self-motion, and the arm stage's choice.

A 7-DOF arm reaching a 6-D hand pose has a one-dimensional self-motion (the
elbow swivel). The full posture needs joint angles that put the hand on the
target with the best manipulability over that self-motion. :func:`arm_ik` does
it for any 7-DOF arm: damped least squares on the pose error, plus the
gradient of log-manipulability projected into the Jacobian's null space (so it
moves along the self-motion without leaving the pose), joint limits by
clipping, a fixed iteration budget. An S-R-S arm (DRC-Hubo's) is solved in
closed form instead (:mod:`reach_jax.swivel`); :func:`solve_arm` picks one by
:attr:`ArmIKOptions.method`. The reach table has its own search
(:func:`reach_jax.table.table_cell`).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
from jax import lax

from reach_jax._util import linalg
from reach_jax._util.linalg import full_precision
from reach_jax._util.validate import in_range
from reach_jax.errors import InvalidParameterError, UnknownNameError
from reach_jax.kinematics import arm_fk, arm_jacobian, rot_x, rot_y
from reach_jax.manipulability import log_manipulability_reg, manipulability_from_jacobian
from reach_jax.robot import ArmChain
from reach_jax.swivel import GRIDS as SWIVEL_GRIDS
from reach_jax.swivel import SwivelOptions, structure_of, swivel_ik

METHODS = ("auto", "swivel", "dls")


@dataclasses.dataclass(frozen=True)
class ArmIKOptions:
    """Static settings of the arm stage: :func:`arm_ik`'s iteration, and the method :func:`solve_arm` uses.

    Attributes:
        n_iter: fixed number of iterations with manipulability ascent.
        n_polish: further iterations of plain DLS (no ascent, damping/10) that
            close the pose error the ascent leaves.
        damping: DLS damping λ (m): J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹.
        null_gain: step along the projected ∇ log MM (rad per unit gradient).
        max_step: largest |Δq_i| per iteration (rad).
        pos_tol: position error (m) below which the pose counts as reached.
        rot_tol: orientation error (rad) below which the pose counts as reached.
        ascend: climb log-manipulability along the self-motion (off: plain DLS).
        method: how the full posture's arm stage solves: "swivel" (the closed form of an S-R-S arm
            searched along the swivel angle, :func:`reach_jax.swivel.swivel_ik`; DRC-Hubo's arm), "dls"
            (this iteration from the table's posture, any 7-DOF arm), or "auto" (default): "swivel" where
            the arm is S-R-S. "auto" is decided while tracing, from the arm's numbers: a robot passed as a
            traced argument of a user's ``jax.jit`` leaves it undecided, and "dls" runs (pass "swivel").
        n_swivel, n_golden, swivel_grid: the swivel search's samples, golden-section steps and how its
            samples run ("auto", "loop" or "vector"; :class:`reach_jax.swivel.SwivelOptions`).
    """

    n_iter: int = 30
    n_polish: int = 10
    damping: float = 0.02
    null_gain: float = 0.2
    max_step: float = 0.3
    pos_tol: float = 1e-4
    rot_tol: float = 1e-3
    ascend: bool = True
    method: str = "auto"
    n_swivel: int = 24
    n_golden: int = 8
    swivel_grid: str = "auto"

    def __post_init__(self):
        if self.method not in METHODS:
            raise UnknownNameError(f"ArmIKOptions.method: {self.method!r} is not one of {METHODS}")
        if self.swivel_grid not in SWIVEL_GRIDS:
            raise UnknownNameError(f"ArmIKOptions.swivel_grid: {self.swivel_grid!r} is not one of {SWIVEL_GRIDS}")
        r = functools.partial(in_range, "ArmIKOptions")
        r("n_swivel", self.n_swivel, 2, integer=True)
        r("n_golden", self.n_golden, 0, integer=True)
        r("n_iter", self.n_iter, 0, integer=True)
        r("n_polish", self.n_polish, 0, integer=True)
        r("damping", self.damping, 0.0)
        r("null_gain", self.null_gain, 0.0)
        for name in ("max_step", "pos_tol", "rot_tol"):
            r(name, getattr(self, name), 0.0, low_open=True)


@full_precision
def pose_error(q: jax.Array, p_target: jax.Array, R_target: jax.Array, arm: ArmChain) -> jax.Array:
    """(6,) error [p_t − p; ½ Σ_i r_i × r_t,i] of the palm pose in the shoulder frame (m, rad)."""
    p, R = arm_fk(q, arm)
    e_rot = 0.5 * jnp.sum(jnp.cross(R.T, R_target.T), axis=0)
    return jnp.concatenate([p_target - p, e_rot])


@full_precision
def _dls(J, e, damping):
    """Jᵀ (J Jᵀ + λ² I)⁻¹ e and the operator x ↦ Jᵀ (J Jᵀ + λ² I)⁻¹ J x, unrolled 6×6."""
    rows = [J[i] for i in range(6)]
    A = linalg.gram(rows)
    A = [[A[i][j] + (damping**2 if i == j else 0.0) for j in range(6)] for i in range(6)]
    L, d = linalg.ldl(A)

    def apply(v6):
        y = linalg.ldl_solve(L, d, [v6[i] for i in range(6)])
        return J.T @ jnp.stack(y)

    return apply(e), lambda x: apply(J @ x)


@full_precision
def arm_ik(
    p_target: jax.Array,
    R_target: jax.Array,
    q_init: jax.Array,
    arm: ArmChain,
    options: ArmIKOptions = ArmIKOptions(),
):
    """Joint angles putting the palm at (``p_target`` (3,) m, ``R_target`` (3, 3)) in the shoulder frame.

    Args:
        q_init: (7,) starting joint angles (radians).

    Returns:
        ``(q (7,), reached (bool), mm (scalar, eq. 2.1), err (6,))``.
    """
    q_min = jnp.asarray(arm.q_min, q_init.dtype)
    q_max = jnp.asarray(arm.q_max, q_init.dtype)
    grad_logmm = jax.grad(log_manipulability_reg)

    def step(q, damping, climb):
        e = pose_error(q, p_target, R_target, arm)
        J = arm_jacobian(q, arm)
        dq, proj = _dls(J, e, damping)
        if climb:
            g = grad_logmm(q, arm)
            dq = dq + options.null_gain * (g - proj(g))
        big = jnp.max(jnp.abs(dq))
        dq = dq * jnp.minimum(1.0, options.max_step / jnp.maximum(big, 1e-12))
        return jnp.clip(q + dq, q_min, q_max)

    q = jnp.clip(q_init, q_min, q_max)
    q = lax.fori_loop(0, options.n_iter, lambda _, q: step(q, options.damping, options.ascend), q)
    q = lax.fori_loop(0, options.n_polish, lambda _, q: step(q, 0.1 * options.damping, False), q)
    e = pose_error(q, p_target, R_target, arm)
    reached = pose_reached(q, p_target, R_target, arm, e, options)
    mm = manipulability_from_jacobian(arm_jacobian(q, arm))
    return q, reached, mm, e


def pose_reached(q, p_target, R_target, arm: ArmChain, e, options: ArmIKOptions) -> jax.Array:
    """Whether the palm at ``q`` is on the pose: |e_p| ≤ pos_tol and a rotation error of at most asin(rot_tol).

    :func:`pose_error`'s rotation part has norm sin φ for a rotation error φ, so it vanishes at φ = π as at 0;
    the test also asks tr(R_targetᵀ R) > 1 (φ < π/2), which tells the two apart.
    """
    _, R = arm_fk(q, arm)
    same_half = jnp.sum(R * R_target) > 1.0
    return (jnp.linalg.norm(e[:3]) <= options.pos_tol) & (jnp.linalg.norm(e[3:]) <= options.rot_tol) & same_half


@full_precision
def reach_rotation(u: jax.Array) -> jax.Array:
    """(3, 3) rotation R_y(a) R_x(b) that maps the arm's rest direction −z onto the unit vector ``u``.

    This is the "reach frame" in which the reach table's hand orientations are
    expressed: the table is built for a hand straight below the shoulder.
    """
    b = jnp.arcsin(jnp.clip(u[1], -1.0, 1.0))
    a = jnp.arctan2(-u[0], -u[2])
    return rot_y(a) @ rot_x(b)


@full_precision
def seed_configs(q_table: jax.Array, u: jax.Array) -> jax.Array:
    """(S, 7) IK seeds for a target in direction ``u`` from the table's best rest-direction posture.

    Seed 0 is the table posture itself; seed 1 points the shoulder at ``u``
    (pitch/roll from :func:`reach_rotation`'s angles) keeping the table's
    elbow and wrist.
    """
    b = jnp.arcsin(jnp.clip(u[1], -1.0, 1.0))
    a = jnp.arctan2(-u[0], -u[2])
    pointed = q_table.at[0].add(a).at[1].add(b)
    return jnp.stack([q_table, pointed])


@full_precision
def best_of_seeds(p_target, R_target, seeds, arm, options: ArmIKOptions = ArmIKOptions()):
    """Run :func:`arm_ik` from each seed (S, 7) and keep the reached result of highest MM.

    Returns ``(q, reached, mm, err)`` like :func:`arm_ik`; if no seed reaches
    the pose, the one with the smallest pose error.
    """
    qs, ok, mms, errs = jax.vmap(lambda s: arm_ik(p_target, R_target, s, arm, options))(seeds)
    err_norm = jnp.linalg.norm(errs, axis=-1)
    score = jnp.where(ok, mms, -1.0 - err_norm)
    i = jnp.argmax(score)
    return qs[i], ok[i], mms[i], errs[i]


def resolve_method(options: ArmIKOptions, arm: ArmChain) -> ArmIKOptions:
    """``options`` with method "auto" decided for ``arm`` where its numbers are known ("swivel" for an
    S-R-S arm, else "dls"); unchanged where they are traced or the method is already explicit. Raises
    :class:`~reach_jax.errors.InvalidParameterError` for "swivel" on a (concrete) arm that is not S-R-S."""
    srs = structure_of(arm)
    if options.method == "swivel" and srs is False:
        raise InvalidParameterError(
            'ArmIKOptions(method="swivel") needs an S-R-S arm (joints 1-3 and 5-7 each intersecting with '
            'orthogonal axes); this one is not: use "dls" or "auto"'
        )
    if options.method != "auto" or srs is None:
        return options
    return dataclasses.replace(options, method="swivel" if srs else "dls")


@full_precision
def solve_arm(p_target, R_target, seeds, arm: ArmChain, options: ArmIKOptions = ArmIKOptions()):
    """The arm stage of a full posture: the palm at (``p_target`` (3,) m, ``R_target`` (3, 3)) in the
    shoulder frame with the highest MM found, by ``options.method`` (:class:`ArmIKOptions`).

    ``seeds``: a function returning the (S, 7) starts of the "dls" iteration (only called for it).
    Returns ``(q (7,), reached, mm, err (6,))`` like :func:`arm_ik`.
    """
    if resolve_method(options, arm).method == "swivel":
        o = SwivelOptions(options.n_swivel, options.n_golden, pos_tol=options.pos_tol, rot_tol=options.rot_tol,
                          grid=options.swivel_grid)  # fmt: skip
        return swivel_ik(p_target, R_target, arm, o)
    return best_of_seeds(p_target, R_target, seeds(), arm, options)
