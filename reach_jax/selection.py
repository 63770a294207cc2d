"""Posture selection end to end, for one target: table lookup → pelvis solve → arm → manipulability check.

Single-instance, pure functions (``solve_pelvis_one``, ``select_posture``, ``select_posture_two_hands``)
and :class:`PostureSolution`. Their batched entry points (``solve_pelvis``, ``select_postures``,
``select_postures_two_hands``) live in :mod:`reach_jax.batch`. Under jit nothing raises: each lane has a
:class:`~reach_jax.Status`, and a lane's NaN input never reaches another lane.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax._util.linalg import full_precision, keep, one_like
from reach_jax.arm import ArmIKOptions, seed_configs, solve_arm
from reach_jax.implicit import attach
from reach_jax.kinematics import shoulder_position
from reach_jax.posture import energy_term, total_objective
from reach_jax.refine import target_pose
from reach_jax.robot import HANDS, Hand, HumanoidModel
from reach_jax.solver import PelvisProblem, SolverOptions, lm_pelvis
from reach_jax.status import Status
from reach_jax.table import ReachTable, lookup_band, lookup_l0, nearest_q


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PostureSolution:
    """Result of a posture query; leading axes are the batch (absent for one instance).

    Attributes:
        theta: (..., 3) pelvis tasks: θ1 height offset (m), θ2 pitch, θ3 yaw (rad).
        lam: (...,) Lagrange multiplier λ of eq. 2.9 (sign convention of 2.9.1);
            (..., 2) for two hands.
        l0: (...,) shoulder-to-target distance used (m); (..., 2) for two hands.
        status: (...,) int32 :class:`Status` codes.
        iterations: (...,) LM iterations until the convergence test held, or −1
            unless ``SolverOptions(track_iterations=True)``.
        kkt: (...,) final scaled KKT error (dimensionless).
        q_arm: (..., 7) arm joint angles (rad), (..., 2, 7) for two hands
            [right, left]; None from :func:`~reach_jax.batch.solve_pelvis`.
        mm: (...,) achieved manipulability √det(JJᵀ) (eq. 2.1) at the full
            posture, (..., 2) for two hands; None from :func:`~reach_jax.batch.solve_pelvis`.
        hand_error: (...,) palm position error (m) at the full posture; None
            from :func:`~reach_jax.batch.solve_pelvis`.
    """

    theta: jax.Array
    lam: jax.Array
    l0: jax.Array
    status: jax.Array
    iterations: jax.Array
    kkt: jax.Array
    q_arm: jax.Array | None = None
    mm: jax.Array | None = None
    hand_error: jax.Array | None = None

    @property
    def ok(self) -> np.ndarray:
        """Mask of valid answers (CONVERGED, BOUND_LIMITED or REFINED)."""
        return Status.is_ok(self.status)

    def summary(self) -> dict[str, int]:
        """Lanes per status name."""
        return Status.counts(self.status)


# ----------------------------------------------------------------------------- single instance


def _all_finite(*xs) -> jax.Array:
    ok = jnp.array(True)
    for x in xs:
        ok = ok & jnp.all(jnp.isfinite(x))
    return ok


def _pelvis(
    targets, l0s, theta0, weights, payload, robot: HumanoidModel, hands: tuple[str, ...], options: SolverOptions
):
    """lm_pelvis on arrays: targets (m, 3), l0s (m,), payload (kg).

    With ``options.implicit_diff`` the LM iterations run on stopped inputs and
    the solution is re-attached to them by the implicit function theorem
    (:mod:`reach_jax.implicit`), so derivatives never go through the loop.
    """
    dt = theta0.dtype
    payload = jnp.asarray(payload, dt)
    w_disp, w_energy = options.objective_weights()
    spec = (w_disp, w_energy, options.energy)

    def solve(targets, l0s, theta0, weights, payload, robot):
        f = functools.partial(jnp.asarray, dtype=dt)
        extra = None
        if w_energy:

            def energy(t):
                return w_energy * energy_term(t, targets, theta0, payload, robot, hands, options.energy)

            def extra(th):
                t = jnp.stack(th)
                v, g = jax.value_and_grad(energy)(t)
                H = jax.hessian(energy)(t)
                return v, [g[i] for i in range(3)], [[H[i, k] for k in range(3)] for i in range(3)]

        problem = PelvisProblem(
            targets=[[targets[j, k] for k in range(3)] for j in range(len(hands))],
            l0=[l0s[j] for j in range(len(hands))],
            theta0=[theta0[i] for i in range(3)],
            weights=[weights[i] for i in range(3)],
            d12=[f(robot.d12_signed(h)) for h in hands],
            lb=f(robot.lb),
            theta01=f(robot.theta01),
            lo=[f(robot.theta_min[i]) for i in range(3)],
            hi=[f(robot.theta_max[i]) for i in range(3)],
        )
        return lm_pelvis(problem, options, extra)

    data = (targets, l0s, theta0, weights, payload, robot)
    if not options.implicit_diff:
        return solve(*data)
    out = solve(*jax.lax.stop_gradient(data))
    Q = jax.lax.stop_gradient(jnp.concatenate([out.theta, out.lam]))
    Q = attach(Q, out.active, out.status, data, hands, spec)
    objective = total_objective(Q[:3], targets, theta0, weights, payload, robot, hands, *spec)
    return out._replace(theta=Q[:3], lam=Q[3:], kkt=jax.lax.stop_gradient(out.kkt), objective=objective)


_SAFE_TARGET = (0.3, -0.3, 0.6)

MM_RTOL = 1e-3
"""Default relative tolerance on the manipulability: a valid lane has mm ≥ mm_des·(1 − MM_RTOL)."""

PASSES = 4
"""table → pelvis → arm passes of :func:`~reach_jax.batch.select_postures` (:func:`select_posture`'s ``passes``)."""


@full_precision
def solve_pelvis_one(
    target: jax.Array,
    l0: jax.Array,
    theta0: jax.Array,
    weights: jax.Array,
    robot: HumanoidModel,
    hand: Hand = "right",
    options: SolverOptions = SolverOptions(),
    payload: jax.Array | float = 0.0,
) -> PostureSolution:
    """The reduced problem for one target: min f(Θ) s.t. ‖T − P(Θ)‖ = l0 within bounds (eq. 2.7–2.12).

    Differentiable: ``jax.grad`` / ``jax.jacfwd`` of the returned ``theta``
    and ``lam`` w.r.t. the target, l0, Θ0, W_S, the payload or the robot's
    parameters use the implicit function theorem on the KKT system
    (:mod:`reach_jax.implicit`); lanes whose status is not a valid answer get
    zero derivatives. Works under ``jax.vmap``.

    Args:
        target: (3,) T (m, world frame). l0: shoulder-to-target distance (m).
        theta0: (3,) initial posture Θ0. weights: (3,) W_S (eq. 2.17).
        options: solver settings, including the objective (displacement or
            energy, §2.3). payload: kg in the hand, for the energy objective.

    Returns:
        A :class:`PostureSolution` without arm fields. A non-finite input gives
        ``NONFINITE_INPUT`` and NaN outputs for this lane only.
    """
    payload = jnp.asarray(payload, theta0.dtype)
    finite = _all_finite(target, l0, theta0, weights, payload)
    target = jnp.where(finite, target, jnp.asarray(_SAFE_TARGET, target.dtype))
    l0 = jnp.where(finite, l0, 0.5)
    theta0 = jnp.where(finite, theta0, 0.0)
    weights = jnp.where(finite, weights, 1.0)
    payload = jnp.where(finite, payload, 0.0)
    out = _pelvis(target[None], l0[None], theta0, weights, payload, robot, (hand,), options)
    nan = jnp.asarray(jnp.nan, theta0.dtype)
    return PostureSolution(
        theta=jnp.where(finite, out.theta, nan),
        lam=jnp.where(finite, out.lam[0], nan),
        l0=jnp.where(finite, l0, nan),
        status=jnp.where(finite, out.status, Status.NONFINITE_INPUT).astype(jnp.int32),
        iterations=jnp.where(finite, out.iterations, -1),
        kkt=jnp.where(finite, out.kkt, nan),
    )


@full_precision
def _arm(target, theta, rpy, l0, table: ReachTable, robot: HumanoidModel, hand: str, ik: ArmIKOptions):
    """Arm IK at the selected pelvis posture, in the torso frame. Returns (q, reached, mm, pos_err)."""
    T_local, R_target = target_pose(theta, target, rpy, robot, hand)
    dist = jnp.linalg.norm(T_local)
    u = T_local / jnp.where(dist > 0, dist, 1.0)
    arm = jax.tree_util.tree_map(lambda x: jnp.asarray(x, theta.dtype), robot.arm_for(hand))
    q, reached, mm, err = solve_arm(T_local, R_target, lambda: seed_configs(nearest_q(table, rpy, l0), u), arm, ik)
    return q, reached, mm, jnp.linalg.norm(err[:3])


def _arm_status(status, mm_ok, reached, mm, mm_des, mm_rtol):
    status = jnp.where(Status.is_ok_jax(status) & ~reached, Status.ARM_IK_FAILED, status)
    status = jnp.where(Status.is_ok_jax(status) & (mm < mm_des * (1.0 - mm_rtol)), Status.MM_SHORTFALL, status)
    return jnp.where(mm_ok, status, Status.MM_TOO_HIGH).astype(jnp.int32)


@full_precision
def select_posture(
    target: jax.Array,
    mm_des: jax.Array,
    orientation: jax.Array,
    theta0: jax.Array,
    weights: jax.Array,
    robot: HumanoidModel,
    table: ReachTable,
    hand: Hand = "right",
    options: SolverOptions = SolverOptions(),
    ik_options: ArmIKOptions = ArmIKOptions(),
    mm_rtol: float = MM_RTOL,
    passes: int = PASSES,
    payload: jax.Array | float = 0.0,
    reach: str = "band",
) -> PostureSolution:
    """Full posture for one target: the shoulder distance from eq. 2.3's table, pelvis, arm, check.

    Args:
        target: (3,) reaching point (m). mm_des: desired manipulability (eq. 2.1).
        orientation: (3,) hand orientation (rad) in the reach frame, as in the table.
        theta0, weights: (3,) Θ0 and W_S. table: the reach table of ``hand``.
        mm_rtol: relative tolerance: a converged lane has mm ≥ mm_des·(1 − mm_rtol).
        payload: kg in the hand, for the energy objective (``options.objective``).
        passes: table → pelvis → arm passes. The table holds the best
            manipulability for a hand straight below the shoulder; in other
            directions the arm can fall short, and each further pass asks the
            table for mm_des·(mm_des / mm_achieved) (so a shorter l0).
        reach: how the table's answer constrains the shoulder distance ‖T − P(Θ)‖:
            "band" (default): within the band of distances whose best manipulability
            is ≥ mm_des (:func:`~reach_jax.table.lookup_band`). For the displacement
            objective the optimum over the band is the equality solve at the band end
            nearest to the standing distance ‖T − P(Θ0)‖, and Θ0 itself when that lies
            in the band (docs/derivations.md#the-distance-band); other objectives use
            the same distance. "paper": equal to the band's far end, l0 = g⁻¹(mm_des)
            (eq. 2.3, the paper).
    """
    sol, _ = select_passes(
        target, mm_des, orientation, theta0, weights, robot, table, hand, options, ik_options, mm_rtol, passes,
        payload, reach,
    )  # fmt: skip
    return sol


@full_precision
def select_passes(
    target, mm_des, orientation, theta0, weights, robot, table, hand, options, ik_options, mm_rtol, passes, payload,
    reach, retry=None, d_near=None,
):  # fmt: skip
    """``select_posture`` and its retry state ``(ask, frac, settled)``: ``settled`` lanes met mm_des, or no
    retry can help them (non-finite input, mm_des above the table). ``retry``: the ``(ask, frac)`` to start
    from (default: the first pass); the batched entry points re-run unsettled lanes from it. ``d_near``:
    :func:`retry_distance` of the lane, when the caller computed it (only a retry, frac > 0, reads it)."""
    finite = _all_finite(target, mm_des, orientation)
    mm_safe = jnp.where(finite, mm_des, 0.0)
    rpy = jnp.where(finite, orientation, 0.0)
    tgt = jnp.where(finite, target, jnp.asarray(_SAFE_TARGET, target.dtype))

    # the nearest distance only moves a retry's l0 (frac > 0): one pass from the start needs none
    first_only = retry is None and passes == 1
    if d_near is None and reach == "band" and not first_only:
        d_near = nearest_distance(tgt, robot, hand)

    def one_pass(ask, frac):
        l0, mm_ok = _shoulder_distance(table, ask, rpy, tgt, theta0, robot, hand, reach, frac, d_near)
        red = solve_pelvis_one(jnp.where(finite, target, jnp.nan), l0, theta0, weights, robot, hand, options, payload)
        theta_safe = jnp.where(jnp.isfinite(red.theta), red.theta, 0.0)
        q, reached, mm, perr = _arm(tgt, theta_safe, rpy, l0, table, robot, hand, ik_options)
        return red, mm_ok, q, reached, mm, perr

    def refine(_, carry):
        # A pass that met mm_des is kept; the others try again (a fixed budget, one compiled copy of the
        # pipeline). The table holds the best manipulability for a hand straight below the shoulder; in
        # other directions the arm can fall short of it, or miss the orientation, at the band's end.
        # "band": l0 moves 0.1, 0.35, then all of the way from the first choice to the retry target, the band's
        # middle or the nearest distance the pelvis reaches if that is further (_RETRY, _shoulder_distance; the
        # recall against the band's middle alone: benchmarks/RESULTS.md, Why the defaults). "paper": a short arm
        # asks the table for more manipulability, mm_des·(mm_des / mm), so a shorter l0 (a failed
        # pelvis solve or IK repeats).
        ask, frac, done, best = carry
        res = one_pass(ask, frac)
        return advance(ask, frac, done, best, res)

    def advance(ask, frac, done, best, res):
        red, _, _, reached, mm, _ = res
        arm_ok = Status.is_ok_jax(red.status) & reached
        good = arm_ok & (mm >= mm_safe * (1.0 - mm_rtol))
        short = arm_ok & ~good & (mm > 0)
        best = res if best is None else jax.tree_util.tree_map(lambda b, r: jnp.where(done, b, r), best, res)
        retry = ~done & ~good
        if reach == "paper":
            ask = jnp.where(retry & short, ask * jnp.minimum(mm_safe / jnp.where(short, mm, 1.0), 1.5), ask)
        else:
            steps = jnp.asarray(_RETRY, frac.dtype)  # the next fraction after the one just tried
            nxt = steps[jnp.minimum(jnp.sum(steps <= frac), steps.size - 1)]
            frac = jnp.where(retry, nxt, frac)
        return ask, frac, done | good, best

    ask0, frac0 = (mm_safe, jnp.zeros((), mm_safe.dtype)) if retry is None else retry
    ask0, frac0 = jnp.where(finite, ask0, mm_safe), jnp.where(finite, frac0, 0.0)
    start = (jnp.asarray(ask0, mm_safe.dtype), jnp.asarray(frac0, mm_safe.dtype), jnp.array(False))
    if passes == 1:  # one call: a loop would trace the pipeline three times (its shape, its body, batched)
        loop = advance(*start, None, one_pass(*start[:2]))
    else:
        init = jax.tree_util.tree_map(lambda x: jnp.zeros(x.shape, x.dtype), jax.eval_shape(one_pass, mm_safe, 0.0))
        loop = jax.lax.fori_loop(0, passes, refine, (*start, init))
    ask, frac, done, (red, mm_ok, q, reached, mm, perr) = loop
    status = _arm_status(red.status, mm_ok, reached, mm, mm_safe, mm_rtol)
    bad = ~finite | (red.status == Status.NONFINITE_INPUT)
    nan = jnp.asarray(jnp.nan, q.dtype)
    sol = dataclasses.replace(
        red,
        status=jnp.where(bad, Status.NONFINITE_INPUT, status).astype(jnp.int32),
        q_arm=jnp.where(bad, nan, q),
        mm=jnp.where(bad, nan, mm),
        hand_error=jnp.where(bad, nan, perr),
    )
    return sol, (ask, frac, done | bad | ~mm_ok)


REACH = ("band", "paper")


_RETRY = (0.1, 0.35, 1.0)  # retries: fractions of the way from the first choice of l0 to the retry target
_NEAR_GRID = 17  # pitch × yaw nodes of the nearest-distance search
_NEAR_SLACK = 0.003  # m beyond the nearest distance: within the feasible set, not at its degenerate minimum


def _shoulder_distance(table, mm_des, rpy, target, theta0, robot, hand, reach: str, frac=0.0, d_near=None):
    """(l0, ok): the distance the pelvis solve puts the shoulder at (``select_posture``'s ``reach``).

    ``frac`` ∈ [0, 1] ("band" only): that fraction of the way from the first choice (the standing distance
    clipped to the band) to the retry target, for a retry. The target is the band's middle, or, where the
    pelvis cannot bring the shoulder that close, ``d_near`` (the nearest distance it reaches,
    :func:`nearest_distance`) plus ``_NEAR_SLACK``, within the band.
    """
    if reach == "paper":
        return lookup_l0(table, mm_des, rpy)
    l_lo, l_hi, ok = lookup_band(table, mm_des, rpy)
    first = _standing_in_band(l_lo, l_hi, target, theta0, robot, hand)
    goal = 0.5 * (l_lo + l_hi)
    if d_near is not None:
        goal = jnp.maximum(goal, jnp.minimum(d_near + _NEAR_SLACK, l_hi))
    return first + frac * (goal - first), ok


@full_precision
def retry_distance(target, mm_des, orientation, robot: HumanoidModel, hand: str):
    """The ``d_near`` of :func:`select_passes` for one lane: :func:`nearest_distance` of its target (a
    placeholder target where the lane's input is not finite, as ``select_passes`` uses)."""
    finite = _all_finite(target, mm_des, orientation)
    return nearest_distance(jnp.where(finite, target, jnp.asarray(_SAFE_TARGET, target.dtype)), robot, hand)


@full_precision
def nearest_distance(target, robot: HumanoidModel, hand: str, n: int = _NEAR_GRID):
    """The least shoulder-to-target distance (m) over pitch × yaw within the bounds, the height at each node in
    closed form (θ1 = T_z − P_z(θ1 = 0), clipped to its bounds; eq. 2.6): an n × n grid over the bounds, then
    an n × n grid one coarse step either side of its best node. A distance the pelvis reaches exactly (at the
    best node), a little above the least over the whole box."""
    lo, hi = robot.theta_min, robot.theta_max
    d12 = robot.d12_signed(hand)

    def best(p_lo, p_hi, y_lo, y_hi):
        # eq. 2.6 at θ1 = 0 on the (pitch, yaw) grid, (n, n), from the sines of n pitches and n yaws (as
        # kinematics.shoulder_position, whose meshgrid form takes n² of each), and no (n, n, 3) array
        t2, t3 = jnp.linspace(p_lo, p_hi, n)[:, None], jnp.linspace(y_lo, y_hi, n)[None, :]
        # kept (linalg.keep): else XLA's CPU takes the n sines once per grid node, inside the grid's fusion
        s2, c2 = keep([jnp.sin(t2), jnp.cos(t2)], one_like(t2))
        s3, c3 = keep([jnp.sin(t3), jnp.cos(t3)], one_like(t3))
        px, py, pz = robot.lb * s2 - d12 * c2 * s3, d12 * c3, robot.theta01 + robot.lb * c2 + d12 * s2 * s3
        t1 = jnp.clip(target[2] - pz, lo[0], hi[0])
        d2 = ((target[0] - px) ** 2 + (target[1] - py) ** 2 + (target[2] - pz - t1) ** 2).ravel()
        k = jnp.argmin(d2)
        return jnp.sqrt(d2[k]), t2[k // n, 0], t3[0, k % n]

    _, p, y = best(lo[1], hi[1], lo[2], hi[2])
    hp, hy = (hi[1] - lo[1]) / (n - 1), (hi[2] - lo[2]) / (n - 1)
    d, _, _ = best(jnp.maximum(p - hp, lo[1]), jnp.minimum(p + hp, hi[1]), jnp.maximum(y - hy, lo[2]),
                   jnp.minimum(y + hy, hi[2]))  # fmt: skip
    return d


def _standing_in_band(l_lo, l_hi, target, theta0, robot, hand):
    # Θ0 projected onto the bounds: the feasible posture nearest to Θ0 (docs/derivations.md#the-distance-band)
    th = jnp.clip(jnp.where(jnp.isfinite(theta0), theta0, 0.0), robot.theta_min, robot.theta_max)
    standing = jnp.linalg.norm(target - shoulder_position(th, robot, hand))
    return jnp.clip(standing, l_lo, l_hi)


@full_precision
def select_posture_two_hands(
    targets: jax.Array,
    mm_des: jax.Array,
    orientations: jax.Array,
    theta0: jax.Array,
    weights: jax.Array,
    robot: HumanoidModel,
    tables: tuple[ReachTable, ReachTable],
    options: SolverOptions = SolverOptions(),
    ik_options: ArmIKOptions = ArmIKOptions(),
    mm_rtol: float = MM_RTOL,
    payload: jax.Array | float = 0.0,
) -> PostureSolution:
    """Both hands on two points with one pelvis posture (Fig. 7c): two constraints 2.7.2, λ ∈ R².

    Args:
        targets: (2, 3) [right, left] reaching points (m). mm_des: (2,).
        orientations: (2, 3) hand orientations (rad). tables: (right, left).
        payload: kg held by both hands (split equally), for the energy objective.
    """
    finite = _all_finite(targets, mm_des, orientations, theta0, weights, payload)
    tg = jnp.where(finite, targets, jnp.asarray([[0.3, -0.3, 0.6], [0.3, 0.3, 0.6]], targets.dtype))
    mm_safe = jnp.where(finite, mm_des, 0.0)
    rpy = jnp.where(finite, orientations, 0.0)
    th0 = jnp.where(finite, theta0, 0.0)
    w = jnp.where(finite, weights, 1.0)
    lk = [lookup_l0(tables[j], mm_safe[j], rpy[j]) for j in range(2)]
    l0 = jnp.stack([lk[0][0], lk[1][0]])
    mm_ok = lk[0][1] & lk[1][1]
    out = _pelvis(tg, l0, th0, w, jnp.where(finite, payload, 0.0), robot, HANDS, options)
    arms = [_arm(tg[j], out.theta, rpy[j], l0[j], tables[j], robot, HANDS[j], ik_options) for j in range(2)]
    status = out.status
    for j in range(2):
        status = _arm_status(status, mm_ok, arms[j][1], arms[j][2], mm_safe[j], mm_rtol)
    nan = jnp.asarray(jnp.nan, th0.dtype)

    def mask(x):
        return jnp.where(finite, x, nan)

    return PostureSolution(
        theta=mask(out.theta),
        lam=mask(out.lam),
        l0=mask(l0),
        status=jnp.where(finite, status, Status.NONFINITE_INPUT).astype(jnp.int32),
        iterations=out.iterations,
        kkt=mask(out.kkt),
        q_arm=mask(jnp.stack([a[0] for a in arms])),
        mm=mask(jnp.stack([a[2] for a in arms])),
        hand_error=mask(jnp.maximum(arms[0][3], arms[1][3])),
    )
