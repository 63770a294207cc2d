"""The batched entry points of posture selection: jit, vmap, padding, chunking and the CPU's host passes.

``solve_pelvis``, ``select_postures`` and ``select_postures_two_hands`` validate eagerly (a clear
:class:`~reach_jax.errors.ReachJaxError` on bad input) and run the single-instance functions of
:mod:`reach_jax.selection` over a batch, in one place for the compile policy: the jitted programs
(``solve_pelvis_batch``, ``select_batch``) are keyed by their static settings, and on the CPU the host
paths compile per bucket of lanes, not per batch size. Traced (inside a user's ``jit``/``vmap``/``grad``)
the retries run on a pool compacted on the device (:func:`_pooled_passes`), with no host round trip.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax._util import sharding
from reach_jax._util import validate as V
from reach_jax._util.progress import progress_bar
from reach_jax._util.sharding import Devices
from reach_jax.arm import ArmIKOptions, resolve_method
from reach_jax.errors import InvalidParameterError, ShapeError, UnknownNameError
from reach_jax.kinematics import shoulder_position
from reach_jax.refine import MODES as REFINE_MODES
from reach_jax.refine import RefineOptions, refine_best, resolve_mode
from reach_jax.robot import HANDS, Hand, HumanoidModel, check_hand, drc_hubo
from reach_jax.selection import (
    MM_RTOL,
    PASSES,
    REACH,
    PostureSolution,
    retry_distance,
    select_passes,
    select_posture_two_hands,
    solve_pelvis_one,
)
from reach_jax.solver import SolverOptions, combine_starts, needs_fallback
from reach_jax.status import Status
from reach_jax.table import ReachTable, reach_table


def _mask_invalid(sol: PostureSolution) -> PostureSolution:
    """NaN in the posture fields (θ, λ, q_arm, mm, hand_error) of every lane whose status is not a valid answer.

    A failed lane's last iterate is no answer, and it depends on how the lane was solved (the
    fallback's chunking): the batched entry points never return it. ``status``, ``l0``, ``kkt`` and
    ``iterations`` stay, to tell why.
    """
    ok = Status.is_ok_jax(sol.status)

    def nan(x):
        if x is None:
            return None
        return _lane_where(ok, x, jnp.asarray(jnp.nan, x.dtype))

    return dataclasses.replace(
        sol, theta=nan(sol.theta), lam=nan(sol.lam), q_arm=nan(sol.q_arm), mm=nan(sol.mm),
        hand_error=nan(sol.hand_error),
    )  # fmt: skip


def _finish(sol: PostureSolution, invalid: str) -> PostureSolution:
    return _mask_invalid(sol) if invalid == "nan" else sol


@functools.partial(jax.jit, static_argnames=("hand", "options"))
def solve_pelvis_batch(targets, l0, theta0, weights, payload, robot, hand, options):
    def one(t, l, t0, w, p):
        return solve_pelvis_one(t, l, t0, w, robot, hand, options, p)

    return _mask_invalid(jax.vmap(one)(targets, l0, theta0, weights, payload))


_LANE_FIELDS = ("theta", "lam", "l0", "status", "iterations", "kkt", "q_arm", "mm", "hand_error")
"""The per-lane fields of a single-hand PostureSolution, as the host paths write lanes back."""

_SELECT_STATIC = ("hand", "options", "ik_options", "mm_rtol", "invalid", "reach", "refine", "refine_options")


def _select_batch_lanes(
    targets, mm_des, orientation, theta0, weights, payload, live, robot, table, hand, options, ik_options, mm_rtol,
    invalid="nan", reach="band", refine="off", refine_options=RefineOptions(),
):  # fmt: skip
    args = (targets, mm_des, orientation, theta0, weights)
    sol = _pooled_passes((*args, payload), live, robot, table, hand, options, ik_options, mm_rtol, reach)
    refine = resolve_mode(refine, robot.arm)  # here the robot is traced: "auto" is "off" (select_postures decides it)
    if refine != "off":  # on a pool of the lanes refined: "failed" those the two stages miss, "all" every one
        need = sol.status != Status.NONFINITE_INPUT
        need = need & ~Status.is_ok_jax(sol.status) if refine == "failed" else need
        need = need if live is None else need & jnp.asarray(live, bool)  # padding lanes are never refined
        out = _pooled_refine((*args, sol.theta, sol.q_arm), need, robot, hand, refine_options, ik_options, mm_rtol)
        sol = _take_refined(sol, out, args[0], args[3], args[4], robot, hand, refine)
    return _finish(sol, invalid)


@functools.partial(jax.jit, static_argnames=_SELECT_STATIC)
def select_batch(
    targets, mm_des, orientation, theta0, weights, payload, robot, table, hand, options, ik_options, mm_rtol,
    invalid="nan", reach="band", refine="off", refine_options=RefineOptions(),
):  # fmt: skip
    """``select_posture`` over a batch (every lane live): the program under a user's ``jit``."""
    return _select_batch_lanes(
        targets, mm_des, orientation, theta0, weights, payload, None, robot, table, hand, options, ik_options,
        mm_rtol, invalid, reach, refine, refine_options,
    )  # fmt: skip


_select_block = jax.jit(_select_batch_lanes, static_argnames=_SELECT_STATIC)
"""``select_batch`` with a per-lane ``live`` mask (padding lanes False, never solved): the eager blocks."""


def _refine_lanes(targets, mm_des, orientation, theta0, weights, theta_s, q_s, robot, hand, options, ik_options,
                  mm_rtol):  # fmt: skip
    def one(t, m, o, t0, w, th, q):
        return refine_best(t, m, o, th, q, t0, w, robot, hand, options, ik_options, mm_rtol)

    return jax.vmap(one)(targets, mm_des, orientation, theta0, weights, theta_s, q_s)


_refine_batch = jax.jit(_refine_lanes, static_argnames=("hand", "options", "ik_options", "mm_rtol"))


def _take_refined(sol: PostureSolution, out: dict, targets, theta0, weights, robot, hand, mode: str):
    """``sol`` with the refined posture in the lanes where it is valid and the two-stage answer is not
    (``mode`` "failed"), or also where it is lower (``mode`` "all"). Such lanes get status REFINED, the shoulder
    distance reached as ``l0``, and NaN λ and KKT error (no reduced problem was solved)."""
    ok = Status.is_ok_jax(sol.status)
    current = jnp.sum(weights * (sol.theta - theta0) ** 2, axis=-1)
    better = ~ok | ((mode == "all") & (out["objective"] < current))
    take = out["valid"] & better & (sol.status != Status.NONFINITE_INPUT)
    dist = jnp.linalg.norm(targets - shoulder_position(out["theta"], robot, hand), axis=-1)
    nan = jnp.full_like(sol.kkt, jnp.nan)

    def pick(new, old):
        return _lane_where(take, new.astype(old.dtype), old)

    return dataclasses.replace(
        sol, theta=pick(out["theta"], sol.theta), q_arm=pick(out["q"], sol.q_arm), mm=pick(out["mm"], sol.mm),
        hand_error=pick(out["hand_error"], sol.hand_error), l0=pick(dist, sol.l0), lam=pick(nan, sol.lam),
        kkt=pick(nan, sol.kkt), iterations=pick(jnp.full_like(sol.iterations, -1), sol.iterations),
        status=pick(jnp.full_like(sol.status, Status.REFINED), sol.status),
    )  # fmt: skip


def _refine_on_host(sol: PostureSolution, args, robot, hand, mode, options, ik_options, mm_rtol):
    """The refinement of the lanes that need it only (all finite lanes for "all"), compacted into chunks of
    _FALLBACK_CHUNK lanes and a last one of the next power of two (at least 64) of the lanes left, so that
    padding costs at most as much as the lanes themselves and few sizes are ever compiled."""
    status = np.asarray(sol.status)
    lanes = status != Status.NONFINITE_INPUT
    if mode == "failed":
        lanes &= ~Status.is_ok(status)
    ids = np.nonzero(lanes)[0]
    if ids.size == 0:
        return sol
    host = [np.asarray(a) for a in args[:5]] + [np.asarray(sol.theta), np.asarray(sol.q_arm)]
    outs = []
    for s in range(0, ids.size, _FALLBACK_CHUNK):
        part = ids[s : s + _FALLBACK_CHUNK]
        size = min(_FALLBACK_CHUNK, _bucket(part.size))
        outs.append(_on_lanes(_refine_batch, host, part, size, (robot, hand, options, ik_options, mm_rtol), None))
    out = {k: np.concatenate([o[k] for o in outs]) for k in outs[0]}
    part_sol = jax.tree_util.tree_map(lambda v: None if v is None else jnp.asarray(np.asarray(v)[ids]), sol)
    a = [jnp.asarray(np.asarray(x)[ids]) for x in (args[0], args[3], args[4])]
    new = _take_refined(part_sol, jax.tree_util.tree_map(jnp.asarray, out), a[0], a[1], a[2], robot, hand, mode)
    full = jax.tree_util.tree_map(np.array, sol)
    for name in _LANE_FIELDS:
        getattr(full, name)[ids] = np.asarray(getattr(new, name))
    return jax.tree_util.tree_map(jnp.asarray, full)


def _pooled_passes(
    args, live, robot, table, hand, options, ik_options, mm_rtol, reach, chunk=None, whole_first=False
) -> PostureSolution:
    """select_posture's passes over a batch, every pass on a pool of the lanes that still need one.

    The answers of :func:`~reach_jax.selection.select_posture`'s in-lane loop (a lane's passes and their order
    are the same), at the cost of the passes that run: a lane leaves the pool once it met mm_des, or no retry
    can help it, or it had ``PASSES`` passes. Each step runs one pass on the next ``chunk`` lanes of the pool
    (gathered by ``jnp.nonzero`` with a static size, scattered back); a step with an empty pool is skipped
    (``lax.cond``). The step budget is static, so the program has one copy of the pass (two with
    ``whole_first``), runs under a user's ``jit``, ``vmap`` and ``grad`` (a fixed-trip ``fori_loop``), and never
    leaves a lane short of its passes.
    Under a ``vmap`` over whole batches the skip becomes a select, and every step runs.

    ``args``: (targets, mm_des, orientation, theta0, weights, payload), N lanes each. ``live``: (N,) bool or
    None (all): lanes False (padding) never run: they hold zeros and status MAX_ITER (no answer). ``chunk``:
    lanes a step; default N split evenly into ⌈N/256⌉ steps, at most 8 (:func:`_pool_chunk`): the first passes
    take that many steps, and skip the nearest distance that only a retry reads; the retries (about a fifth of
    the lanes on random targets) a few more. Every step costs a full chunk (empty slots repeat lane N − 1, and
    are dropped). The step budget is static, ``P·⌈N/chunk⌉ + P`` with P = PASSES (PASSES − 1 with
    ``whole_first``): full steps, at most one short step of first passes, and at most P − 1 steps that run the
    whole remaining pool.

    ``whole_first``: the first pass runs on all N lanes at once, before the loop, and the pool holds the retries
    only: a second copy of the pass in the program (compiled once more), but no pool search, gather and scatter
    over N for each of the first passes' steps; padding lanes run it too (on the copies of a live lane they hold)
    and keep the unsolved state. Off by default: on an H200 those steps' kernels took about 10 of
    the program's 26 ms at 1e6 lanes, but the variant has no GPU timing yet (benchmarks/RESULTS.md,
    ``benchmarks/select_variants.py``).
    """
    n = int(args[0].shape[0])
    c = _pool_chunk(n, chunk)
    passes = PASSES - 1 if whole_first else PASSES
    steps = passes * -(-n // c) + passes  # ⌊passes·N/c⌋ full steps at most, then ≤ passes on a small pool

    @jax.jit  # traced once: eval_shape below and the loop's body share the trace
    def run(lanes, ask, frac):
        return _pass_lanes(lanes, ask, frac, robot, table, hand, options, ik_options, mm_rtol, reach)

    mm = args[1]
    zeros = jnp.zeros(n, mm.dtype)
    shape = jax.eval_shape(run, [x[:c] for x in args], mm[:c], zeros[:c])[0]
    sol = jax.tree_util.tree_map(lambda s: jnp.zeros((n, *s.shape[1:]), s.dtype), shape)
    # a lane never solved (padding, live False) reads "not converged", never as an answer; every live lane's first
    # pass overwrites it
    sol = dataclasses.replace(sol, status=jnp.full(n, Status.MAX_ITER, sol.status.dtype))
    done = jnp.zeros(n, jnp.int32)  # passes run

    def step(carry):
        sol, ask, frac, settled, done = carry
        pool = ~settled & (done < PASSES)
        fresh = pool & (done == 0)
        pool = jnp.where(jnp.any(fresh), fresh, pool)  # first passes first: their steps skip the nearest distance
        idx, take, slot = _slots(pool, c)
        part, (a, f, s) = run([_gather(x, take, slot) for x in args], ask[take], jnp.where(slot, frac[take], 0.0))

        def put(full, new):
            return full.at[idx].set(new, mode="drop")

        sol = jax.tree_util.tree_map(put, sol, part)
        return sol, put(ask, a), put(frac, f), put(settled, s), put(done, done[take] + 1)

    def body(_, carry):
        pending = jnp.any(~carry[3] & (carry[4] < PASSES))
        return jax.lax.cond(pending, step, lambda x: x, carry)

    settled = jnp.zeros(n, bool) if live is None else ~jnp.asarray(live, bool)
    if whole_first:  # every lane's first pass at once; padding lanes keep the unsolved state
        part, (a, f, s) = run(list(args), mm, zeros)
        solved = ~settled
        sol = jax.tree_util.tree_map(lambda new, old: _lane_where(solved, new, old), part, sol)
        mm, zeros, settled, done = (jnp.where(solved, a, mm), jnp.where(solved, f, zeros), settled | s,
                                    solved.astype(jnp.int32))  # fmt: skip
    init = (sol, mm, zeros, settled, done)
    return jax.lax.fori_loop(0, steps, body, init)[0]


_POOL_STEPS = 8  # select_batch: the first pass in this many steps (_pooled_passes), the refinement too
_POOL_MIN_CHUNK = 256  # the least lanes a pool step runs (the whole batch below it)


def _pool_chunk(n: int, chunk: int | None = None) -> int:
    """Lanes a pool step runs: ``chunk`` if given, else N split evenly into ⌈N/256⌉ steps, at most _POOL_STEPS
    (``c·⌈N/c⌉ − N < ⌈N/c⌉``: whole steps never run many lanes beyond N)."""
    if chunk:
        return min(n, chunk)
    steps = min(_POOL_STEPS, -(-n // _POOL_MIN_CHUNK))
    return -(-n // steps)


def _slots(mask, c: int):
    """The first ``c`` lanes where ``mask`` is True: their indices ``idx`` (N for an empty slot, dropped by a
    scatter with ``mode="drop"``), the lanes to gather (``take``, an empty slot repeats lane N − 1) and which
    slots hold a lane (``slot``)."""
    n = mask.shape[0]
    idx = jnp.nonzero(mask, size=c, fill_value=n)[0]
    return idx, jnp.minimum(idx, n - 1), idx < n


def _gather(x, take, slot):
    """``x[take]``; an empty slot's copy of lane N − 1 sends no gradient back to it."""
    g = x[take]
    return _lane_where(slot, g, jax.lax.stop_gradient(g))


def _lane_where(mask, a, b):
    """``jnp.where`` of a per-lane ``mask`` (N,) over ``a`` (N, ...) and ``b``: the mask broadcast along a lane's
    trailing axes."""
    return jnp.where(mask.reshape(mask.shape + (1,) * (jnp.ndim(a) - mask.ndim)), a, b)


def _pooled_refine(lanes, need, robot, hand, options, ik_options, mm_rtol, chunk=None) -> dict:
    """:func:`~reach_jax.refine.refine_best` on the lanes where ``need`` is True only, as :func:`_refine_lanes`
    would give them; the other lanes hold zeros (``valid`` False: :func:`_take_refined` keeps their answer).

    ``lanes``: (targets, mm_des, orientation, theta0, weights, theta_start, q_start), N lanes each; ``need``:
    (N,) bool. Each of ⌈N/chunk⌉ steps (a static budget) refines the next ``chunk`` lanes of the pool; a step
    with an empty pool is skipped (``lax.cond``), so k lanes in need cost ⌈k/chunk⌉·chunk lane refinements
    (on the G1's 2,048 random targets, 294 in need: 2 of 8 steps), and no lane in need costs none. Under a
    ``vmap`` over whole batches every step runs. ``chunk``: default as :func:`_pooled_passes`'s
    (:func:`_pool_chunk`): below 257 lanes one step of all of them.
    """
    n = int(need.shape[0])
    c = _pool_chunk(n, chunk)

    @jax.jit  # traced once: eval_shape below and the loop's body share the trace
    def run(part):
        return _refine_lanes(*part, robot, hand, options, ik_options, mm_rtol)

    shape = jax.eval_shape(run, [x[:c] for x in lanes])
    out = jax.tree_util.tree_map(lambda v: jnp.zeros((n, *v.shape[1:]), v.dtype), shape)

    def step(carry):
        out, left = carry
        idx, take, slot = _slots(left, c)
        part = run([_gather(x, take, slot) for x in lanes])
        out = jax.tree_util.tree_map(lambda full, new: full.at[idx].set(new, mode="drop"), out, part)
        return out, left.at[idx].set(False, mode="drop")

    def body(_, carry):
        return jax.lax.cond(jnp.any(carry[1]), step, lambda x: x, carry)

    return jax.lax.fori_loop(0, -(-n // c), body, (out, need))[0]


def _pass_lanes(lanes, ask, frac, robot, table, hand, options, ik_options, mm_rtol, reach):
    """One pass of ``select_passes`` in every lane of ``lanes`` (targets, mm_des, orientation, theta0, weights,
    payload) from its retry state (ask, frac): the solution and the new state (ask, frac, settled). Only a retry
    (frac > 0) reads the nearest distance, so a batch of first passes skips it (``lax.cond``)."""

    def one(t, m, o, t0, w, p, a, f, d):
        return select_passes(t, m, o, t0, w, robot, table, hand, options, ik_options, mm_rtol, 1, p, reach, (a, f), d)

    def near():
        return jax.vmap(lambda t, m, o: retry_distance(t, m, o, robot, hand))(*lanes[:3])

    skip = lambda: jnp.zeros_like(frac)  # noqa: E731
    d = jax.lax.cond(jnp.any(frac > 0), near, skip) if reach == "band" else skip()
    return jax.vmap(one)(*lanes, ask, frac, d)


@functools.partial(jax.jit, static_argnames=("hand", "options", "ik_options", "mm_rtol", "reach"))
def _pass_batch(targets, mm_des, orientation, theta0, weights, payload, ask, frac, robot, table, hand, options,
                ik_options, mm_rtol, reach):  # fmt: skip
    """:func:`_pass_lanes` as one program: the CPU's host passes (:func:`_select_on_host`)."""
    lanes = (targets, mm_des, orientation, theta0, weights, payload)
    return _pass_lanes(lanes, ask, frac, robot, table, hand, options, ik_options, mm_rtol, reach)


def _select_on_host(args, robot, table, hand, options, ik_options, mm_rtol, reach, devices, progress=False):
    """select_postures on the CPU: one pass in every lane, then further passes for the unsettled lanes only,
    compacted on the host.

    The same passes and answers as :func:`_pooled_passes` and the in-lane loop of ``select_posture``. One
    program runs them all, in chunks of _FALLBACK_CHUNK lanes (first passes and retries alike; padding lanes
    copy the chunk's first; fewer lanes: the next power of two, at least 64), compiled once, not per N.
    ``select_postures`` runs it above _POOL_MAX lanes, where it beat pooled blocks by about 15 % at 1e5 lanes
    (benchmarks/RESULTS.md). ``progress``: a progress bar over the first passes (on an interactive stderr).
    """
    mm = args[1]
    static = (robot, table, hand, options, ik_options, mm_rtol, reach)
    n = int(mm.shape[0])
    chunk = min(_FALLBACK_CHUNK, _bucket(n))
    host = [np.asarray(a) for a in args]
    state = [np.array(host[1]), np.zeros(n, host[1].dtype), np.zeros(n, bool)]  # ask, frac, settled
    out = None
    with progress_bar(n, "selecting postures", enabled=progress and n > chunk) as bar:
        for k in range(PASSES):
            redo = np.arange(n) if k == 0 else np.nonzero(~state[2])[0]
            for s in range(0, redo.size, chunk):
                ids = redo[s : s + chunk]
                idx = _padded(ids, chunk)
                extra = (jnp.asarray(state[0][idx]), jnp.asarray(state[1][idx]))
                alt, st = _on_lanes(_pass_batch, host, ids, chunk, static, devices, extra)
                if out is None:  # the first chunk's fields, as writable host arrays of N lanes
                    out = jax.tree_util.tree_map(lambda v: np.zeros((n, *v.shape[1:]), v.dtype), alt)
                for name in _LANE_FIELDS:
                    getattr(out, name)[ids] = getattr(alt, name)
                for j in range(3):
                    state[j][ids] = st[j]
                if k == 0:
                    bar.advance(ids.size)
    return jax.tree_util.tree_map(jnp.asarray, out)


@functools.partial(jax.jit, static_argnames=("options", "ik_options", "mm_rtol"))
def _select_two_batch(
    targets, mm_des, orientations, theta0, weights, payload, robot, tables, options, ik_options, mm_rtol
):
    def one(t, m, o, t0, w, p):
        return select_posture_two_hands(t, m, o, t0, w, robot, tables, options, ik_options, mm_rtol, payload=p)

    return _mask_invalid(jax.vmap(one)(targets, mm_des, orientations, theta0, weights, payload))


INVALID = ("nan", "keep")


def _common(targets, theta0, weights, robot, *extra):
    robot = robot if robot is not None else drc_hubo()
    if not V.traced(robot):
        robot.validate()
    t = V.points(targets)
    n = t.shape[0]
    th0 = V.per_lane(theta0, n, "theta0", 3, default=np.zeros(3))
    w = V.per_lane(weights, n, "weights", 3, default=np.ones(3))
    V.positive(w, "weights")
    if theta0 is not None:  # the default, the model's reference posture, may lie outside a Menagerie robot's bounds
        V.within_bounds(th0, robot.theta_min, robot.theta_max, "theta0", ("θ1 (m)", "θ2 (rad)", "θ3 (rad)"))
    dtype = V.float_dtype(targets, theta0, weights, *extra)
    return robot.astype(dtype), t, n, th0, w, dtype


def solve_pelvis(
    targets,
    l0,
    theta0=None,
    weights=None,
    robot: HumanoidModel | None = None,
    hand: Hand = "right",
    options: SolverOptions | None = None,
    payload=None,
    devices: Devices = None,
) -> PostureSolution:
    """Batched reduced solve with explicit l0 (eq. 2.7–2.12, bounded).

    Args:
        targets: (N, 3) or (3,) reaching points (m).
        l0: scalar or (N,) shoulder-to-target distances (m), > 0.
        theta0: (3,) or (N, 3) initial postures, within the pelvis bounds; default zeros, the
            model's reference posture (standing; a Menagerie robot's straight-legged reference
            can lie above its θ1 bound, and the solve then starts from it clipped).
        weights: (3,) or (N, 3) W_S of eq. 2.17 (> 0); default ones.
        robot: default :func:`reach_jax.drc_hubo`. hand: "right" or "left".
        options: solver settings; ``SolverOptions(objective="energy")``
            selects the energy-optimal posture (§2.3).
        payload: scalar or (N,) kg in the hand (≥ 0), for the energy
            objective; default 0.
        devices: split the batch over several devices (``"all"``, a count,
            devices or a mesh; :mod:`reach_jax._util.sharding`); default the default device.

    Composable: it can be called inside ``jax.jit``, ``jax.vmap`` and
    ``jax.grad`` / ``jax.jacfwd`` (derivatives by the implicit function theorem,
    zero for lanes without a valid answer). Called eagerly on the CPU, the
    fallback start re-runs only the failed lanes (compacted on the host, same
    answers); traced, both starts run in every lane, and value checks give way
    to per-lane statuses.

    Returns:
        :class:`PostureSolution` with leading axis N (q_arm, mm, hand_error None).
    """
    check_hand(hand)
    robot, t, n, th0, w, dtype = _common(targets, theta0, weights, robot, l0)
    l0a = V.per_lane(l0, n, "l0")
    V.positive(l0a, "l0")
    to = functools.partial(V.to_jax, dtype=dtype)
    args = [to(t), to(l0a), to(th0), to(w), to(_payload(payload, n))]
    options = options or SolverOptions()
    sharding.resolve_devices(devices)  # bad names raise before any work
    if not host_fallback_for(options) or V.traced(args, robot):  # traced: both starts in-lane
        return sharding.call(solve_pelvis_batch, args, (robot, hand, options), devices)
    sol = sharding.call(solve_pelvis_batch, args, (robot, hand, dataclasses.replace(options, starts=1)), devices)
    return _fallback_start(sol, args, robot, hand, options)  # failed lanes were NaN already; re-solved ones merge in


def host_fallback_for(options: SolverOptions) -> bool:
    """Whether :func:`solve_pelvis` compacts the second start onto the failed lanes (CPU, energy objectives:
    the displacement objective keeps the lower of both starts' minima, so both run in every lane)."""
    return options.starts > 1 and options.objective != "displacement" and host_fallback()


def host_fallback() -> bool:
    """Whether :func:`solve_pelvis` runs its second start on the failed lanes only (host-side), or in every lane.

    On the CPU, compacting the few per cent of failed lanes on the host and
    re-running only them is cheaper than a second start in every lane. On an
    accelerator the round trip costs more than the arithmetic, so both starts run
    in every lane, in one program (the same rule, ``combine_starts``, picks the
    answer). Figures: benchmarks/RESULTS.md, "Why the defaults".
    """
    return jax.default_backend() == "cpu"


def _fallback_start(sol: PostureSolution, args, robot, hand, options: SolverOptions) -> PostureSolution:
    """Re-run only the lanes the first start failed, from the other start, and merge (``combine_starts``).

    The same rule as the in-lane fallback of ``solve_pelvis_one``, at the cost
    of the failed lanes only. They run in chunks of one fixed size per batch
    size N (⌈N/8⌉ capped at 4096, the last chunk padded): the first start
    fails on a few per cent of lanes, so one chunk of N/8 usually holds them
    all (a chunk of N made a small energy solve cost two full batches). That
    program is compiled with the first call
    of each batch shape, so a second call never compiles.
    """
    status = np.asarray(sol.status)
    redo = np.nonzero(needs_fallback(status) & (status != Status.NONFINITE_INPUT))[0]
    chunk = min(-(-status.shape[0] // 8), _FALLBACK_CHUNK)
    other = dataclasses.replace(options, starts=1, start=options.fallback_start())
    key = (chunk, str(args[0].dtype), robot.name, hand, other)
    host = [np.asarray(a) for a in args]  # index on the host: no eager gather/slice programs to compile
    if key not in _FALLBACK_COMPILED:  # compile it with the first call, so later calls never compile
        solve_pelvis_batch(*[jnp.asarray(a[np.zeros(chunk, int)]) for a in host], robot, hand, other)
        _FALLBACK_COMPILED.add(key)
    if redo.size == 0:
        return sol
    out = jax.tree_util.tree_map(np.array, sol)  # writable host copy
    kkt = out.kkt
    for s in range(0, redo.size, chunk):
        ids = redo[s : s + chunk]
        alt = _on_lanes(solve_pelvis_batch, host, ids, chunk, (robot, hand, other), None)
        take = np.asarray(combine_starts(status[ids], kkt[ids], alt.status, alt.kkt))
        for name in ("theta", "lam", "l0", "status", "iterations", "kkt"):
            getattr(out, name)[ids[take]] = getattr(alt, name)[take]
    return jax.tree_util.tree_map(jnp.asarray, out)


_FALLBACK_CHUNK = 4096
_MIN_BUCKET = 64  # the least lanes a host program is compiled for
_POOL_MAX = 16_384  # select_postures on the CPU: up to this many lanes, one pooled program (_pooled_passes)
_PROGRESS_CHUNK = 65_536  # select_postures(progress=True) on an accelerator
_FALLBACK_COMPILED: set = set()


def _bucket(n: int) -> int:
    """The lanes a host program is compiled for to hold ``n``: the next power of two, at least _MIN_BUCKET."""
    return max(_MIN_BUCKET, 1 << (int(n) - 1).bit_length())


def _on_lanes(program, host, ids: np.ndarray, size: int, static, devices, extra=()):
    """``program`` on the lanes ``ids`` of the host arrays ``host``, padded to ``size`` lanes (one compiled
    shape), with ``extra`` arguments after them; its result cut back to ``ids`` as NumPy."""
    x = [jnp.asarray(a[_padded(ids, size)]) for a in host] + list(extra)
    out = sharding.call(program, x, static, devices)
    return jax.tree_util.tree_map(lambda v: np.asarray(v)[: ids.size], out)


def _on_block(host, ids: np.ndarray, size: int, static, devices):
    """:func:`_on_lanes` of ``_select_block``: the padding lanes are not live, so they are never solved."""
    live = jnp.asarray(np.arange(size) < ids.size)
    return _on_lanes(_select_block, host, ids, size, static, devices, (live,))


def _padded(ids: np.ndarray, size: int) -> np.ndarray:
    """Lane indices ``ids`` padded to ``size`` with copies of the first (the padding lanes are cut off after)."""
    return np.concatenate([ids, np.full(size - ids.size, ids[0])])


def select_postures(
    targets,
    mm_des,
    robot: HumanoidModel | None = None,
    hand: Hand = "right",
    table: ReachTable | None = None,
    orientation=None,
    theta0=None,
    weights=None,
    options: SolverOptions | None = None,
    ik_options: ArmIKOptions | None = None,
    mm_rtol: float = MM_RTOL,
    payload=None,
    devices: Devices = None,
    invalid: str = "nan",
    reach: str = "band",
    refine: str = "auto",
    refine_options: RefineOptions | None = None,
    progress: bool = False,
) -> PostureSolution:
    """Batched full posture selection (paper Fig. 4 plus arm IK), jitted.

    Args:
        targets: (N, 3) or (3,) reaching points (m, world frame).
        mm_des: scalar or (N,) desired manipulability (eq. 2.1), > 0.
        robot: default :func:`reach_jax.drc_hubo`. hand: "right" or "left".
        table: the reach table for (robot, hand); default :func:`reach_table`
            (built once, cached on disk).
        orientation: (3,) or (N, 3) hand orientation (rad) in the reach frame,
            within the table's angle range; default zeros.
        theta0, weights, payload: as in :func:`solve_pelvis`.
        options: solver settings, including the objective (displacement or energy).
        mm_rtol: converged lanes have mm ≥ mm_des·(1 − mm_rtol).
        devices: split the batch over several devices (:mod:`reach_jax._util.sharding`).
        invalid: "nan" (default): lanes whose status is not a valid answer get NaN posture fields;
            "keep": they keep the solver's last iterate (for diagnosis, never an answer).
        reach: "band" (default) or "paper": how the table constrains the shoulder distance
            (:func:`select_posture`).
        ik_options: the arm stage (:class:`~reach_jax.arm.ArmIKOptions`); its method "auto" is decided here
            for ``robot``'s arm: the closed form on an S-R-S arm (DRC-Hubo's), else the iterative IK.
        refine: beyond the paper, the joint refinement of pelvis and arm (:mod:`reach_jax.refine`): "auto"
            (default: "off" on an S-R-S arm such as DRC-Hubo's, "failed" on any other, where the reach table
            depends on the direction from the shoulder; :func:`~reach_jax.refine.resolve_mode`), "off" (the
            two stages alone), "failed" (the lanes the two stages leave without a valid answer,
            but a finite input), or "all" (every lane; the refined posture is kept where it is valid and the
            two stages failed or it is lower). A kept lane has status ``REFINED``. On the CPU only the lanes
            refined run it (compacted on the host); on an accelerator and under a user's jit, steps of up to
            N/8 lanes run until those lanes are done (a pool compacted on the device; below 257 lanes one step
            of all; under a ``vmap`` over whole batches every step). Displacement objective only.
        refine_options: :class:`~reach_jax.refine.RefineOptions`.
        progress: show a progress bar on an interactive stderr for a large batch: on the CPU above 16,384
            lanes (whose passes run in chunks of 4096 lanes anyway); on an accelerator above 65,536 lanes,
            which then run in chunks of 65,536 (the last padded with lanes that are never solved: one
            program, and bounded memory) instead of as one program.

    Each lane runs up to ``PASSES`` passes (table → pelvis → arm), until one meets mm_des. The retries run
    on the unsettled lanes only: on a large CPU batch compacted on the host; on a small one, on an
    accelerator and under a user's ``jit``, on a pool compacted on the device (``jnp.nonzero`` with a static
    size, a fixed step budget; each step runs a chunk of the pool). The answers are the same either way.
    """
    check_hand(hand)
    if invalid not in INVALID:
        raise UnknownNameError(f"invalid: {invalid!r} is not one of {INVALID}")
    if reach not in REACH:
        raise UnknownNameError(f"reach: {reach!r} is not one of {REACH}")
    if refine not in REFINE_MODES:
        raise UnknownNameError(f"refine: {refine!r} is not one of {REFINE_MODES}")
    if refine != "off" and options is not None and options.objective != "displacement":
        if refine != "auto":
            msg = f"refine={refine!r} needs the displacement objective, not {options.objective!r}"
            raise InvalidParameterError(msg)
        refine = "off"  # the refinement minimises the displacement only: "auto" leaves other objectives alone
    base = robot if robot is not None else drc_hubo()  # tables are keyed by the robot as given, before the cast
    refine = resolve_mode(refine, base.arm)
    # unused when off: the default, so that the compiled program is keyed by what it runs
    refine_options = RefineOptions() if refine == "off" or refine_options is None else refine_options
    sharding.resolve_devices(devices)
    robot, t, n, th0, w, dtype = _common(targets, theta0, weights, base, mm_des)
    table = table if table is not None else reach_table(base, hand)
    table = (table if V.traced(base) else table.check(base, hand)).astype(dtype)
    mm = V.per_lane(mm_des, n, "mm_des")
    V.positive(mm, "mm_des")
    rpy = _orientation(orientation, n, table)
    to = functools.partial(V.to_jax, dtype=dtype)
    args = [to(t), to(mm), to(rpy), to(th0), to(w), to(_payload(payload, n))]
    options, ik_options = options or SolverOptions(), resolve_method(ik_options or ArmIKOptions(), base.arm)
    static = (robot, table, hand, options, ik_options, float(mm_rtol), invalid, reach, refine, refine_options)
    if V.traced(args, robot, table):  # inside a user's jit / vmap / grad: pooled on the device, no host round trip
        return sharding.call(select_batch, args, static, devices)
    if host_fallback():  # the CPU: retries for the unsettled lanes only; the refinement too, and the NaN mask after
        if n <= _POOL_MAX:  # a small batch: one pooled program of the next power of two (padding lanes never run)
            size, keep = _bucket(n), (*static[:6], "keep", reach, "off", RefineOptions())
            sol = _on_block([np.asarray(a) for a in args], np.arange(n), size, keep, devices)
            sol = jax.tree_util.tree_map(jnp.asarray, sol)
        else:  # compacted on the host: at 1e5 lanes about 15 % faster than pooled blocks (benchmarks/RESULTS.md)
            sol = _select_on_host(args, robot, table, hand, options, ik_options, float(mm_rtol), reach, devices,
                                  progress)  # fmt: skip
        if refine != "off":
            sol = _refine_on_host(sol, args, robot, hand, refine, refine_options, ik_options, float(mm_rtol))
        return _finish(sol, invalid)
    if not progress or n <= _PROGRESS_CHUNK:  # one program, every lane live
        return sharding.call(_select_block, [*args, jnp.ones(n, bool)], static, devices)
    host, parts = [np.asarray(a) for a in args], []
    with progress_bar(n, "selecting postures") as bar:  # one program for every chunk: the last one padded
        for s in range(0, n, _PROGRESS_CHUNK):
            ids = np.arange(s, min(s + _PROGRESS_CHUNK, n))
            parts.append(_on_block(host, ids, _PROGRESS_CHUNK, static, devices))
            bar.advance(ids.size)
    return jax.tree_util.tree_map(lambda *xs: jnp.asarray(np.concatenate(xs)), *parts)


def select_postures_two_hands(
    targets_right,
    targets_left,
    mm_des,
    robot: HumanoidModel | None = None,
    tables: tuple[ReachTable, ReachTable] | None = None,
    orientations=None,
    theta0=None,
    weights=(1.0, 1.0, 100.0),
    options: SolverOptions | None = None,
    ik_options: ArmIKOptions | None = None,
    mm_rtol: float = MM_RTOL,
    payload=None,
) -> PostureSolution:
    """Two-hand reaching (Fig. 7c): one pelvis posture, each hand on its point.

    The default W_S = (1, 1, 100) makes yaw expensive, as Fig. 7b does to keep
    the torso square to an object held with both hands.

    Args:
        targets_right, targets_left: (N, 3) or (3,) points (m).
        mm_des: scalar, (2,) [right, left] or (N, 2).
        tables: (right, left) reach tables; default built/cached.
        orientations: (2, 3) or (N, 2, 3) hand orientations (rad); default zeros.
    """
    base = robot if robot is not None else drc_hubo()  # tables are keyed by the robot as given, before the cast
    robot, tr, n, th0, w, dtype = _common(targets_right, theta0, weights, base, mm_des)
    tl = V.points(targets_left, "targets_left")
    if tl.shape != tr.shape:
        raise ShapeError(f"targets_left: shape {tl.shape} differs from targets_right {tr.shape}")
    if tables is None:
        tables = (reach_table(base, "right"), reach_table(base, "left"))
    tables = tuple((tb if V.traced(base) else tb.check(base, h)).astype(dtype) for tb, h in zip(tables, HANDS))
    mm = V.per_lane(mm_des, n, "mm_des", 2)
    V.positive(mm, "mm_des")
    rpy = np.stack([_orientation(None if orientations is None else np.asarray(orientations)[..., j, :], n, tables[j])
                    for j in range(2)], axis=1)  # fmt: skip
    to = functools.partial(V.to_jax, dtype=dtype)
    return _select_two_batch(
        to(np.stack([tr, tl], axis=1)), to(mm), to(rpy), to(th0), to(w), to(_payload(payload, n)), robot, tables,
        options or SolverOptions(), resolve_method(ik_options or ArmIKOptions(), base.arm), float(mm_rtol),
    )  # fmt: skip


def _payload(payload, n: int) -> np.ndarray:
    """(N,) payload masses (kg), ≥ 0; default 0."""
    p = V.per_lane(payload, n, "payload", default=0.0)
    V.nonnegative(p, "payload")
    return p


def _orientation(orientation, n: int, table: ReachTable) -> np.ndarray:
    rpy = V.per_lane(orientation, n, "orientation", 3, default=np.zeros(3))
    if V.traced(rpy, table):
        return rpy
    lim = float(np.max(np.abs(np.asarray(table.angles)))) + 1e-6
    finite = np.isfinite(rpy)
    if np.any(np.abs(rpy[finite]) > lim):
        from reach_jax.errors import InvalidParameterError

        raise InvalidParameterError(
            f"orientation: angles must lie within the reach table's ±{np.rad2deg(lim):.0f}° (got "
            f"{np.rad2deg(np.max(np.abs(rpy[finite]))):.1f}°)"
        )
    return rpy
