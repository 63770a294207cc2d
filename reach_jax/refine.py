"""Joint refinement of pelvis and arm: the full posture problem solved from the two-stage answer.

Beyond the paper (issue 18, goal 9). The two stages (table → pelvis → arm) choose the pelvis for a
shoulder distance the table says is good for a hand straight below the shoulder. In other directions,
and on arms whose shoulder is not spherical (the G1's, Apollo's), the manipulability at that distance
differs, so the two-stage answer can fall short of ``mm_des`` where a posture exists, or pay more
pelvis displacement than needed. The refinement solves the full problem in all 10 variables
x = (Θ, q) from a start:

    min  Σ W_i (θ_i − θ0_i)²   s.t.   hand pose(Θ, q) = target pose(Θ),   MM(q) ≥ mm_des,
         Θ within the pelvis bounds, q within the joint limits,

where the target pose is the one :func:`reach_jax.select_posture` asks of the arm: the palm on the target
point, oriented ``reach_rotation(u) · rot_xyz(orientation)``, u the shoulder-to-target direction in the
torso frame (docs/derivations.md#joint-refinement).

Method, one lane, fixed budget (:class:`RefineOptions`): projected Levenberg–Marquardt on the penalty
residual [√W (Θ − Θ0); ρ·(position error, (R − R_target)/√2); ρ·max(0, log(mm_des (1 + margin)) − log MM)]
for increasing ρ, the bounds by projection, each step accepted only if it lowers the penalty; then damped
least squares on the pose alone at the final Θ (:func:`reach_jax.arm.arm_ik` without ascent), so the hand
is on the target to the arm's tolerance. The answer is checked, not trusted: a lane is valid only if the
pose is reached and MM ≥ mm_des (1 − mm_rtol). The objective found is a local minimum of the penalty
problem (not certified by KKT conditions); :func:`reach_jax.select_postures` keeps it only where it is
valid and the two-stage answer is not, or (``refine="all"``) where it is also lower.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from reach_jax._util.linalg import full_precision
from reach_jax._util.validate import in_range
from reach_jax.arm import ArmIKOptions, arm_ik, reach_rotation
from reach_jax.kinematics import arm_fk, arm_jacobian, pelvis_rotation, rot_xyz, shoulder_position
from reach_jax.manipulability import log_manipulability_reg, manipulability_from_jacobian
from reach_jax.robot import Hand, HumanoidModel

MODES = ("auto", "off", "failed", "all")
"""``select_postures(refine=...)``: "auto" (decided per arm by :func:`resolve_mode`); no refinement; refine
the lanes the two stages leave without a valid answer; refine every lane and keep the lower valid answer."""


def resolve_mode(mode: str, arm) -> str:
    """``mode`` with "auto" decided for ``arm``: "off" on an S-R-S arm, "failed" on any other.

    The reach table (eq. 2.3) stores one best manipulability per distance and orientation, taken for a hand
    straight below the shoulder. With a spherical shoulder (S-R-S) the other directions give the same
    value, so the two stages are the whole method. Without one (the Menagerie G1 and Apollo), other
    directions differ by tens of per cent, and the two stages alone miss postures an independent optimiser
    finds; the refinement of the missed lanes recovers them (recall figures: benchmarks/RESULTS.md,
    "select_postures(refine="auto")"). Where the arm's numbers are traced (a robot passed
    as a traced argument of a user's ``jax.jit``) "auto" stays "off".
    """
    if mode != "auto":
        return mode
    from reach_jax.swivel import structure_of

    return "failed" if structure_of(arm) is False else "off"


@dataclasses.dataclass(frozen=True)
class RefineOptions:
    """Static settings of :func:`refine_posture`.

    Attributes:
        rounds: penalty weights ρ of the pose error (per m, per rad) and of the manipulability hinge,
            one LM round each, in order.
        iters: LM iterations per round.
        damping: initial LM damping μ (relative to the diagonal of JᵀJ, plus μ·1e-6 absolute).
        mm_margin: the hinge aims at mm_des (1 + mm_margin), so that the pose polish at the end, which
            does not climb MM, keeps MM ≥ mm_des.
        polish: damped-least-squares iterations on the pose alone at the final Θ.
        arm_starts: starts besides the given one (:func:`refine_best`): the given Θ with arm postures
            spread over the middle half of the joint ranges (a Halton sequence). On the G1's 96 key
            postures of the removal grid (``refine="failed"``, the whole squat range as θ1's bound): 88
            valid with 8 spread starts, of the 90 the independent full-posture optimiser
            (tests/oracle_full.py) solves, against 64 from the two stages alone; from the two-stage arm
            alone, 13 of 33 failed lanes were rescued (with a slightly shallower bound).
    """

    rounds: tuple[float, ...] = (10.0, 100.0, 1000.0)
    iters: int = 15
    damping: float = 1e-3
    mm_margin: float = 0.01
    polish: int = 10
    arm_starts: int = 8

    def __post_init__(self):
        object.__setattr__(self, "rounds", tuple(float(v) for v in self.rounds))  # hashable: a static jit argument
        r = functools.partial(in_range, "RefineOptions")
        r("iters", self.iters, 1, integer=True)
        r("polish", self.polish, 1, integer=True)
        r("arm_starts", self.arm_starts, 0, integer=True)
        r("damping", self.damping, 0.0, low_open=True)
        r("mm_margin", self.mm_margin, 0.0)
        if not self.rounds:
            raise ValueError("RefineOptions.rounds: at least one penalty weight")
        for rho in self.rounds:
            r("rounds", rho, 0.0, low_open=True)


@full_precision
def target_pose(theta: jax.Array, target: jax.Array, orientation: jax.Array, robot: HumanoidModel,
                hand: Hand = "right"):  # fmt: skip
    """The palm pose the arm must reach at pelvis posture ``theta`` (3,), in the torso frame.

    Returns:
        ``(p (3,) m, R (3, 3))``: p = R_Pᵀ (target − P(Θ)) (eq. 2.6), R = reach_rotation(p / |p|) ·
        rot_xyz(orientation), as the two-stage selection asks of the arm.
    """
    P = shoulder_position(theta, robot, hand)
    p = pelvis_rotation(theta).T @ (target - P)
    dist = jnp.linalg.norm(p)
    u = p / jnp.where(dist > 0, dist, 1.0)
    return p, reach_rotation(u) @ rot_xyz(orientation)


def _residual(x, target, orientation, log_goal, theta0, sqrt_w, rho, robot, arm, hand):
    """(16,) the penalty residual of one LM round at x = (Θ, q): displacement (3), pose (3 + 9), MM hinge (1)."""
    theta, q = x[:3], x[3:]
    p_t, R_t = target_pose(theta, target, orientation, robot, hand)
    p, R = arm_fk(q, arm)
    # (R − R_t)/√2, not pose_error's sin-sized vee: that one also vanishes at a rotation error of π
    e = jnp.concatenate([p_t - p, (R - R_t).ravel() / jnp.sqrt(2.0)])
    hinge = jnp.maximum(log_goal - log_manipulability_reg(q, arm), 0.0)
    return jnp.concatenate([sqrt_w * (theta - theta0), rho * e, rho * hinge[None]])


@full_precision
def refine_posture(
    target: jax.Array,
    mm_des: jax.Array,
    orientation: jax.Array,
    theta_start: jax.Array,
    q_start: jax.Array,
    theta0: jax.Array,
    weights: jax.Array,
    robot: HumanoidModel,
    hand: Hand = "right",
    options: RefineOptions = RefineOptions(),
    ik_options: ArmIKOptions = ArmIKOptions(),
):
    """Refine one full posture (Θ, q) jointly (module docstring). Nothing raises; non-finite starts are
    replaced by Θ0 and the arm's mid-range posture.

    Args:
        target: (3,) point (m). mm_des: scalar desired manipulability (eq. 2.1).
        orientation: (3,) hand orientation (rad) in the reach frame.
        theta_start, q_start: (3,) and (7,) the start (e.g. the two-stage answer, valid or not).
        theta0, weights: (3,) Θ0 and W_S of the displacement objective (eq. 2.17).
        ik_options: ``pos_tol``, ``rot_tol`` and ``damping`` of the final pose polish.

    Returns:
        dict: ``theta`` (3,), ``q`` (7,), ``mm``, ``hand_error`` (m), ``reached`` (bool: pose within
        ik_options' tolerances), ``objective`` (Σ W (Θ − Θ0)²).
    """
    dtype = jnp.result_type(theta0)
    arm = jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype), robot.arm_for(hand))
    lo_t, hi_t = jnp.asarray(robot.theta_min, dtype), jnp.asarray(robot.theta_max, dtype)
    lo = jnp.concatenate([lo_t, arm.q_min])
    hi = jnp.concatenate([hi_t, arm.q_max])
    th_s = jnp.where(jnp.all(jnp.isfinite(theta_start)), theta_start, theta0)
    q_s = jnp.where(jnp.all(jnp.isfinite(q_start)), q_start, 0.5 * (arm.q_min + arm.q_max))
    x0 = jnp.clip(jnp.concatenate([th_s, q_s]).astype(dtype), lo, hi)
    log_goal = jnp.log(mm_des * (1.0 + options.mm_margin))
    sqrt_w = jnp.sqrt(weights)
    eye = jnp.eye(10, dtype=dtype)

    def lm_round(x, rho):
        def res(x):
            return _residual(x, target, orientation, log_goal, theta0, sqrt_w, rho, robot, arm, hand)

        def body(_, c):
            x, mu, f = c
            r = res(x)
            J = jax.jacfwd(res)(x)

            def step(free):  # the LM step in the free variables (the others held)
                Jf = J * free
                A = Jf.T @ Jf
                A = A + mu * (jnp.diag(jnp.diag(A)) + 1e-6 * eye) + jnp.diag(1.0 - free)
                return jnp.linalg.solve(A, -(Jf.T @ r))

            dx = step(jnp.ones_like(x))
            # variables on a bound that the step pushes outwards are held there, and the step re-solved
            held = ((x <= lo) & (dx < 0)) | ((x >= hi) & (dx > 0))
            x_new = jnp.clip(x + step(jnp.where(held, 0.0, 1.0).astype(x.dtype)), lo, hi)
            r_new = res(x_new)
            f_new = r_new @ r_new
            better = jnp.isfinite(f_new) & (f_new < f)
            return (jnp.where(better, x_new, x), jnp.where(better, mu / 3.0, mu * 4.0), jnp.where(better, f_new, f))

        r0 = res(x)
        x, _, _ = lax.fori_loop(0, options.iters, body, (x, jnp.asarray(options.damping, dtype), r0 @ r0))
        return x, None

    x, _ = lax.scan(lm_round, x0, jnp.asarray(options.rounds, dtype))
    theta = x[:3]
    p_t, R_t = target_pose(theta, target, orientation, robot, hand)
    polish = dataclasses.replace(ik_options, n_iter=options.polish, n_polish=2, ascend=False)
    q, reached, _, err = arm_ik(p_t, R_t, x[3:], arm, polish)
    mm = manipulability_from_jacobian(arm_jacobian(q, arm))
    return dict(
        theta=theta, q=q, mm=mm, hand_error=jnp.linalg.norm(err[:3]), reached=reached,
        objective=jnp.sum(weights * (theta - theta0) ** 2),
    )  # fmt: skip


def _halton(n: int, dim: int) -> np.ndarray:
    """(n, dim) the Halton points 1..n in [0, 1) (bases: the first ``dim`` primes)."""
    primes = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29][:dim]
    out = np.zeros((n, dim))
    for j, b in enumerate(primes):
        for i in range(n):
            k, f, x = i + 1, 1.0, 0.0
            while k > 0:
                f /= b
                x += f * (k % b)
                k //= b
            out[i, j] = x
    return out


def arm_starts(arm, n: int, dtype) -> jax.Array:
    """(n, 7) arm postures spread over the middle half of the joint ranges (Halton points, rad)."""
    h = jnp.asarray(_halton(n, 7), dtype)
    mid, half = 0.5 * (arm.q_min + arm.q_max), 0.5 * (arm.q_max - arm.q_min)
    return mid + (h - 0.5) * half


@full_precision
def refine_best(target, mm_des, orientation, theta_start, q_start, theta0, weights, robot: HumanoidModel,
                hand: Hand = "right", options: RefineOptions = RefineOptions(),
                ik_options: ArmIKOptions = ArmIKOptions(), mm_rtol: float = 1e-3):  # fmt: skip
    """:func:`refine_posture` from (``theta_start``, ``q_start``) and from ``options.arm_starts`` spread arm
    postures at the same Θ; of the valid results (pose reached, MM ≥ mm_des (1 − mm_rtol)), the one of larger
    MM among those of least objective (a tie, below), else the first start's. Adds ``valid`` (bool) to the
    returned dict.

    Starts often end at the same Θ with different arm postures (the arm's self-motion leaves the objective
    unchanged): objectives within 100 ε·(1 + f_min) of the least f_min are a tie (1.2e-5 in float32, 2.2e-14 in
    float64, below f_min = 1), broken by the larger MM. So the answer does not hang on the last bits of
    rounding, which differ with the batch a lane is solved in (a pool, a host chunk, every lane)."""
    dtype = jnp.result_type(theta0)
    arm = jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype), robot.arm_for(hand))
    qs = jnp.concatenate([q_start[None].astype(dtype), arm_starts(arm, options.arm_starts, dtype)])

    def one(q):
        out = refine_posture(target, mm_des, orientation, theta_start, q, theta0, weights, robot, hand, options,
                             ik_options)  # fmt: skip
        valid = out["reached"] & (out["mm"] >= mm_des * (1.0 - mm_rtol)) & jnp.isfinite(out["objective"])
        return {**out, "valid": valid}

    outs = jax.vmap(one)(qs)
    score = jnp.where(outs["valid"], outs["objective"], jnp.inf)
    best = jnp.min(score)
    tie = outs["valid"] & (score <= best + _TIE_ULPS * jnp.finfo(dtype).eps * (1.0 + jnp.abs(best)))
    k = jnp.where(jnp.any(outs["valid"]), jnp.argmax(jnp.where(tie, outs["mm"], -jnp.inf)), 0)
    return jax.tree_util.tree_map(lambda v: v[k], outs)


_TIE_ULPS = 100.0  # refine_best: objectives 100 ε·(1 + f_min) apart are a tie
