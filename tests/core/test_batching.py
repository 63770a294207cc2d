"""The batched, jitted boundary: vmap equals a loop, shapes and broadcasting, poisoned lanes,
no recompilation, and eager validation errors (STYLE.md "Tests in layers", "Failure").
Compilations are counted with the public jax.monitoring events (tests/_compiles.py).

Reachable targets are built as T = P(Θ*) + l0·u with Θ* inside the pelvis bounds, so a
solution exists. The poisoned ``select_postures`` batch has _N_SELECT lanes, the shape
test_selection.py uses, so the (slow) compilation is shared when both files run.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _compiles import batch_programs, compile_events  # tests/ is on sys.path (pytest's rootdir-relative import)
from hypothesis import given, settings
from hypothesis import strategies as st

import reach_jax as rj

_N = 12  # the small batch every shape/broadcast test uses (one compilation)
_N_POISON = 2000
_N_SELECT = 16
_LOOP_TOL = 1e-12  # vmapped lane vs single-instance call (m, rad)
_DIST_TOL = 1e-9  # ‖T − P‖ = l0 on ok lanes (m)


def _reachable(robot, n, seed):
    """(T, l0, theta0, weights): reachable targets, per-lane Θ0 near standing and W_S in [0.5, 2]."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(robot.theta_min), np.asarray(robot.theta_max)
    th_star = rng.uniform(lo, hi, size=(n, 3))
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    l0 = rng.uniform(0.30, 0.74, size=n)
    T = np.asarray(rj.shoulder_position(jnp.asarray(th_star), robot, "right")) + l0[:, None] * u
    theta0 = 0.2 * rng.uniform(lo, hi, size=(n, 3))
    w = rng.uniform(0.5, 2.0, size=(n, 3))
    return T, l0, theta0, w


def _fields(sol):
    return {k: np.asarray(v) for k, v in vars(sol).items() if v is not None}


# ----------------------------------------------------------------------------- vmap equals loop


_solve_one = jax.jit(rj.solve_pelvis_one, static_argnames=("hand", "options"))


def test_vmap_equals_loop(robot):
    """Each lane of the batch equals the single-instance function on that lane.

    Valid lanes agree to 1e-12 (the vmapped and scalar programs may round differently). A lane
    that did not converge (here the unreachable one) stops at an arbitrary iterate of a diverging
    iteration, where rounding differences are amplified (λ ≈ −1.7e4 differs at 1e-8 relative);
    for it the status must agree and Θ to 1e-6.
    """
    T, l0, theta0, w = _reachable(robot, _N, seed=3)
    T[5] = [5.0, 0.0, 1.0]  # an unreachable lane too
    batch = rj.solve_pelvis(T, l0, theta0=theta0, weights=w, robot=robot)
    statuses = []
    for i in range(len(T)):
        one = _solve_one(
            jnp.asarray(T[i]), jnp.asarray(l0[i]), jnp.asarray(theta0[i]), jnp.asarray(w[i]), robot, "right"
        )
        ok = bool(rj.Status.is_ok(one.status))
        for name, value in _fields(one).items():
            got = np.asarray(getattr(batch, name))[i]
            assert got.shape == value.shape and got.dtype == value.dtype, name
            if not np.issubdtype(value.dtype, np.floating):
                np.testing.assert_array_equal(got, value, err_msg=f"lane {i} {name}")
            elif ok:
                np.testing.assert_allclose(got, value, rtol=_LOOP_TOL, atol=_LOOP_TOL, err_msg=f"lane {i} {name}")
            elif name in ("theta", "lam"):  # no answer: the batched entry point returns NaN, not the last iterate
                assert np.all(np.isnan(got)), f"lane {i} {name}"
        statuses.append(int(one.status))
    assert statuses[5] == rj.Status.UNREACHABLE
    assert sum(rj.Status.is_ok(statuses)) >= 10


# ----------------------------------------------------------------------------- shapes and broadcasting


def test_single_target_is_batch_of_one(robot):
    T, l0, theta0, w = _reachable(robot, _N, seed=3)
    sol = rj.solve_pelvis(T[0], l0[0], theta0=theta0[0], weights=w[0], robot=robot)
    assert sol.theta.shape == (1, 3)
    for name in ("lam", "l0", "status", "iterations", "kkt"):
        assert getattr(sol, name).shape == (1,), name
    assert sol.q_arm is None and sol.mm is None and sol.hand_error is None
    assert sol.theta.dtype == jnp.float64 and sol.status.dtype == jnp.int32
    batch = rj.solve_pelvis(T, l0, theta0=theta0, weights=w, robot=robot)
    assert rj.Status.is_ok(batch.status[0])
    for name, value in _fields(sol).items():
        np.testing.assert_allclose(value[0], np.asarray(getattr(batch, name))[0], rtol=_LOOP_TOL, atol=_LOOP_TOL)


def test_per_lane_equals_broadcast(robot):
    T, _, _, _ = _reachable(robot, _N, seed=4)
    th0, w = np.array([0.01, 0.05, -0.02]), np.array([1.0, 2.0, 0.5])
    broadcast = rj.solve_pelvis(T, 0.55, theta0=th0, weights=w, robot=robot)
    per_lane = rj.solve_pelvis(
        T, np.full(_N, 0.55), theta0=np.tile(th0, (_N, 1)), weights=np.tile(w, (_N, 1)), robot=robot
    )
    for name, value in _fields(broadcast).items():
        np.testing.assert_array_equal(value, np.asarray(getattr(per_lane, name)), err_msg=name)
    # Per-lane values really are per lane: changing lane 3's l0 changes only lane 3.
    l0 = np.full(_N, 0.55)
    l0[3] = 0.45
    changed = rj.solve_pelvis(T, l0, theta0=th0, weights=w, robot=robot)
    theta_b, theta_c = np.asarray(broadcast.theta), np.asarray(changed.theta)
    assert np.any(theta_c[3] != theta_b[3])
    np.testing.assert_array_equal(np.delete(theta_c, 3, 0), np.delete(theta_b, 3, 0))
    assert float(changed.l0[3]) == 0.45


# ----------------------------------------------------------------------------- poisoned batches


@pytest.fixture(scope="module")
def poisoned(robot):
    """A clean batch and the same batch with bad lanes mixed in at random positions."""
    T, l0, theta0, w = _reachable(robot, _N_POISON, seed=5)
    clean = rj.solve_pelvis(T, l0, theta0=theta0, weights=w, robot=robot)
    rng = np.random.default_rng(6)
    kinds = ["nan_target", "inf_target", "ninf_target", "nan_l0", "inf_l0", "inf_theta0", "nan_weights", "far"]
    lanes = rng.choice(_N_POISON, size=8 * len(kinds), replace=False).reshape(len(kinds), -1)
    T2, l02, th02, w2 = T.copy(), l0.copy(), theta0.copy(), w.copy()
    for kind, idx in zip(kinds, lanes):
        if kind == "nan_target":
            T2[idx, 1] = np.nan
        elif kind == "inf_target":
            T2[idx, 0] = np.inf
        elif kind == "ninf_target":
            T2[idx, 2] = -np.inf
        elif kind == "nan_l0":
            l02[idx] = np.nan
        elif kind == "inf_l0":
            l02[idx] = np.inf
        elif kind == "inf_theta0":
            th02[idx, 0] = np.inf
        elif kind == "nan_weights":
            w2[idx, 2] = np.nan
        elif kind == "far":
            T2[idx] = T[idx] + 5.0 * np.array([1.0, -1.0, 0.0]) / np.sqrt(2.0)
    bad = rj.solve_pelvis(T2, l02, theta0=th02, weights=w2, robot=robot)
    return clean, bad, dict(zip(kinds, lanes))


def test_poisoned_lanes_get_their_status(poisoned):
    clean, bad, lanes = poisoned
    status = np.asarray(bad.status)
    nonfinite = np.concatenate([v for k, v in lanes.items() if k != "far"])
    np.testing.assert_array_equal(status[nonfinite], rj.Status.NONFINITE_INPUT)
    np.testing.assert_array_equal(status[lanes["far"]], rj.Status.UNREACHABLE)
    # A non-finite lane's outputs are NaN (Status docs); a far lane has no posture either (NaN), but its
    # diagnostics (l0, kkt) stay.
    for name in ("theta", "lam", "l0", "kkt"):
        assert np.all(np.isnan(np.asarray(getattr(bad, name))[nonfinite])), name
    assert np.all(np.isnan(np.asarray(bad.theta)[lanes["far"]]))
    assert np.all(np.isfinite(np.asarray(bad.l0)[lanes["far"]]))


def test_poisoned_lanes_do_not_spoil_others(poisoned):
    """One bad lane never spoils another: every other lane is bit-identical to the clean batch."""
    clean, bad, lanes = poisoned
    others = np.setdiff1d(np.arange(_N_POISON), np.concatenate(list(lanes.values())))
    assert others.size == _N_POISON - 64
    ok = rj.Status.is_ok(clean.status)[others]
    for name, value in _fields(clean).items():
        got = np.asarray(getattr(bad, name))[others]
        np.testing.assert_array_equal(got, value[others], err_msg=name)
        assert not np.any(np.isnan(got[ok])), name  # NaN only where the clean batch had no answer either
    assert ok.mean() > 0.9  # the clean batch is mostly valid answers


def _select_inputs(robot, seed):
    rng = np.random.default_rng(seed)
    T = np.column_stack(
        [rng.uniform(0.2, 0.6, _N_SELECT), rng.uniform(-0.6, -0.1, _N_SELECT), rng.uniform(0.5, 1.2, _N_SELECT)]
    )
    mm = rng.uniform(0.03, 0.05, _N_SELECT)
    rpy = np.zeros((_N_SELECT, 3))
    theta0 = np.zeros((_N_SELECT, 3))
    return T, mm, rpy, theta0


def test_poisoned_select_batch(robot, small_table):
    T, mm, rpy, theta0 = _select_inputs(robot, seed=8)
    kw = dict(robot=robot, hand="right", table=small_table)
    clean = rj.select_postures(T, mm, orientation=rpy, theta0=theta0, **kw)
    T2, mm2, rpy2, th02 = T.copy(), mm.copy(), rpy.copy(), theta0.copy()
    T2[1, 0] = np.nan
    mm2[4] = np.nan
    rpy2[6, 1] = np.nan
    th02[9, 2] = np.inf
    mm2[11] = 10.0  # above the table's maximum
    T2[13] = [5.0, -5.0, 1.0]  # unreachable
    with compile_events() as events:
        bad = rj.select_postures(T2, mm2, orientation=rpy2, theta0=th02, **kw)
    assert batch_programs(events) == []  # same shapes: no recompilation
    status = np.asarray(bad.status)
    nonfinite = [1, 4, 6, 9]
    np.testing.assert_array_equal(status[nonfinite], rj.Status.NONFINITE_INPUT)
    assert status[11] == rj.Status.MM_TOO_HIGH and status[13] == rj.Status.UNREACHABLE
    for name in ("theta", "q_arm", "mm", "hand_error"):
        assert np.all(np.isnan(np.asarray(getattr(bad, name))[nonfinite])), name
        assert np.all(np.isnan(np.asarray(getattr(bad, name))[[11, 13]])), name  # no answer, no posture
    others = np.setdiff1d(np.arange(_N_SELECT), nonfinite + [11, 13])
    ok = rj.Status.is_ok(clean.status)[others]
    for name, value in _fields(clean).items():
        got = np.asarray(getattr(bad, name))[others]
        np.testing.assert_array_equal(got, value[others], err_msg=name)
        assert not np.any(np.isnan(got[ok])), name
    assert rj.Status.is_ok(clean.status).mean() >= 0.75


# ----------------------------------------------------------------------------- compilation


def test_no_recompilation_for_same_shapes(robot):
    T, l0, theta0, w = _reachable(robot, _N, seed=9)
    rj.solve_pelvis(T, l0, theta0=theta0, weights=w, robot=robot)
    T2, l02, theta02, w2 = _reachable(robot, _N, seed=10)
    with compile_events() as events:
        rj.solve_pelvis(T2, l02, theta0=theta02, weights=w2, robot=robot)
        rj.solve_pelvis(T2, 0.5, robot=robot)  # broadcast arguments arrive with the same shapes
        rj.solve_pelvis(T2, 0.5, robot=rj.drc_hubo())  # an equal robot is data, not a static key
    assert batch_programs(events) == []
    # The counter does see a new static option: one program (the displacement solve runs both starts in-lane).
    with compile_events() as events:
        rj.solve_pelvis(T2, 0.5, robot=robot, options=rj.SolverOptions(max_iter=13))
    programs = batch_programs(events)
    assert len(programs) == 1 and "solve_pelvis_batch" in programs[0], programs


# ----------------------------------------------------------------------------- eager validation


_T3 = np.array([[0.3, -0.4, 0.7], [0.4, -0.3, 0.8], [0.2, -0.5, 0.9]])


@pytest.mark.parametrize(
    "kwargs, error, name",
    [
        (dict(targets=_T3[:, :2]), rj.ShapeError, "targets"),
        (dict(targets=np.zeros((2, 3, 3))), rj.ShapeError, "targets"),
        (dict(targets=np.zeros((0, 3))), rj.ShapeError, "targets"),
        (dict(theta0=np.zeros((3, 4))), rj.ShapeError, "theta0"),
        (dict(theta0=np.zeros(2)), rj.ShapeError, "theta0"),
        (dict(l0=np.full(4, 0.5)), rj.ShapeError, "l0"),
        (dict(weights=np.ones((2, 3))), rj.ShapeError, "weights"),
        (dict(targets=_T3.astype(complex)), rj.DtypeError, "targets"),
        (dict(targets=np.array(["0.3", "-0.4", "0.7"])), rj.DtypeError, "targets"),
        (dict(l0=np.array([True, True, False])), rj.DtypeError, "l0"),
        (dict(theta0=np.zeros(3, complex)), rj.DtypeError, "theta0"),
        (dict(weights="ones"), rj.DtypeError, "weights"),
        (dict(hand="middle"), rj.UnknownNameError, "middle"),
        (dict(l0=0.0), rj.InvalidParameterError, "l0"),
        (dict(l0=np.array([0.5, -0.1, 0.5])), rj.InvalidParameterError, "l0"),
        (dict(weights=np.array([1.0, 0.0, 1.0])), rj.InvalidParameterError, "weights"),
        (dict(weights=np.array([1.0, 1.0, -2.0])), rj.InvalidParameterError, "weights"),
    ],
)
def test_solve_pelvis_rejects_bad_input(robot, kwargs, error, name):
    args = dict(targets=_T3, l0=0.5, robot=robot) | kwargs
    with compile_events() as events, pytest.raises(error, match=name) as info:
        rj.solve_pelvis(**args)
    assert isinstance(info.value, rj.ReachJaxError) and isinstance(info.value, ValueError)
    assert batch_programs(events) == []  # raised before tracing


@pytest.mark.parametrize(
    "kwargs, error, name",
    [
        (dict(mm_des=0.0), rj.InvalidParameterError, "mm_des"),
        (dict(mm_des=np.array([0.04, -1.0, 0.04])), rj.InvalidParameterError, "mm_des"),
        (dict(mm_des=np.full(2, 0.04)), rj.ShapeError, "mm_des"),
        (dict(mm_des=np.array([0.04 + 0j] * 3)), rj.DtypeError, "mm_des"),
        (dict(hand="middle"), rj.UnknownNameError, "middle"),
        (dict(orientation=np.zeros((3, 2))), rj.ShapeError, "orientation"),
        (dict(targets=_T3[:, :2]), rj.ShapeError, "targets"),
    ],
)
def test_select_postures_rejects_bad_input(robot, small_table, kwargs, error, name):
    args = dict(targets=_T3, mm_des=0.04, robot=robot, table=small_table) | kwargs
    with compile_events() as events, pytest.raises(error, match=name):
        rj.select_postures(**args)
    assert batch_programs(events) == []


# ----------------------------------------------------------------------------- property


_unit = st.floats(0.0, 1.0, allow_nan=False)
_lane = st.tuples(
    st.tuples(_unit, _unit, _unit),  # Θ* as fractions of the bound ranges
    st.tuples(st.floats(-np.pi, np.pi), st.floats(-np.pi / 2, np.pi / 2)),  # direction u (azimuth, elevation)
    st.floats(0.30, 0.74),  # l0 (m)
)
_PROP_BATCH = 8


@settings(max_examples=25, deadline=None)
@given(lanes=st.lists(_lane, min_size=1, max_size=_PROP_BATCH), perm_seed=st.integers(0, 2**31 - 1))
def test_property_lanes_independent_of_batch(robot, lanes, perm_seed):
    """Reachable targets: a lane's answer does not depend on its position or its neighbours, and ok
    lanes satisfy the constraint 2.7.2."""
    lo, hi = np.asarray(robot.theta_min), np.asarray(robot.theta_max)
    th_star = np.array([lo + np.asarray(f) * (hi - lo) for f, _, _ in lanes])
    az, el = np.array([a for _, a, _ in lanes]).T
    u = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    l0 = np.array([lv for _, _, lv in lanes])
    T = np.asarray(rj.shoulder_position(jnp.asarray(th_star), robot, "right")) + l0[:, None] * u
    n = len(lanes)
    # Pad to a fixed batch (one compilation) with a far, unreachable filler, then permute.
    filler = np.array([[4.0, 4.0, 4.0]])
    T_pad = np.concatenate([T, np.repeat(filler, _PROP_BATCH - n, 0)])
    l0_pad = np.concatenate([l0, np.full(_PROP_BATCH - n, 0.5)])
    perm = np.random.default_rng(perm_seed).permutation(_PROP_BATCH)
    a = rj.solve_pelvis(T_pad, l0_pad, robot=robot)
    b = rj.solve_pelvis(T_pad[perm], l0_pad[perm], robot=robot)
    inv = np.argsort(perm)
    for name, value in _fields(a).items():
        np.testing.assert_array_equal(np.asarray(getattr(b, name))[inv], value, err_msg=name)
    assert np.all(np.asarray(a.status)[n:] == rj.Status.UNREACHABLE)
    theta = np.asarray(a.theta)[:n]
    P = np.asarray(rj.shoulder_position(jnp.asarray(theta), robot, "right"))
    ok = rj.Status.is_ok(a.status)[:n]
    assert np.all(np.abs(np.linalg.norm(T - P, axis=1) - l0)[ok] < _DIST_TOL)
    assert np.all((theta[ok] >= lo) & (theta[ok] <= hi))
    assert np.all(np.isnan(theta[~ok]))  # a lane without an answer has no posture


def test_progress_chunks_an_accelerator_batch_into_one_program(robot, small_table, monkeypatch):
    """``select_postures(progress=True)`` on an accelerator (the in-lane path; here the CPU with its host passes
    turned off) runs a large batch in padded chunks of one size: the answers are the chunk program's, lane for
    lane, and no second program is compiled for the last, short chunk."""
    from reach_jax import batch

    monkeypatch.setattr(batch, "host_fallback", lambda: False)
    monkeypatch.setattr(batch, "_PROGRESS_CHUNK", 64)
    rng = np.random.default_rng(21)
    T = np.column_stack([rng.uniform(0.2, 0.5, 130), rng.uniform(-0.5, -0.2, 130), rng.uniform(0.6, 1.0, 130)])
    kw = dict(robot=robot, hand="right", table=small_table)
    head = rj.select_postures(T[:64], 0.03, **kw)  # the chunk program
    tail = rj.select_postures(np.concatenate([T[128:], np.repeat(T[128:129], 62, axis=0)]), 0.03, **kw)
    with compile_events() as events:
        out = rj.select_postures(T, 0.03, progress=True, **kw)
    assert batch_programs(events) == []  # every chunk, the short last one too, ran the 64-lane program
    assert out.status.shape == (130,)
    np.testing.assert_array_equal(np.asarray(out.status[:64]), np.asarray(head.status))
    np.testing.assert_array_equal(np.asarray(out.theta[:64]), np.asarray(head.theta))
    np.testing.assert_array_equal(np.asarray(out.status[128:]), np.asarray(tail.status[:2]))
    np.testing.assert_array_equal(np.asarray(out.q_arm[128:]), np.asarray(tail.q_arm[:2]))
    assert np.mean(rj.Status.is_ok(np.asarray(out.status))) > 0.5  # the answers are answers, not padding


@pytest.mark.parametrize("reach", ["band", "paper"])
def test_pooled_passes_match_the_in_lane_loop(robot, small_table, reach):
    """``select_batch`` (the program under a user's jit and on an accelerator) runs ``select_posture``'s passes on
    a pool of the lanes that still need one (``batch._pooled_passes``). Its answers are the in-lane loop's, lane
    for lane, for any step width and either reach rule: here 24 lanes in steps of 3 (first passes, retries and a
    short last pool) and of 24. Some lanes need a retry (one pass alone answers them differently), and some a
    third or fourth pass (two passes answer them differently), so the pool runs retries of retries; padding lanes
    (``live`` False) are never solved, read MAX_ITER (no answer) and change no other lane."""
    from reach_jax import batch
    from reach_jax.arm import ArmIKOptions, resolve_method
    from reach_jax.selection import MM_RTOL, PASSES, select_posture
    from reach_jax.solver import SolverOptions

    n = 24
    rng = np.random.default_rng(31)
    T = np.column_stack([rng.uniform(-0.1, 0.6, n), rng.uniform(-0.9, 0.1, n), rng.uniform(0.4, 1.3, n)])
    mm = rng.uniform(0.02, 0.05, n)
    args = (T, mm, np.zeros((n, 3)), np.zeros((n, 3)), np.ones((n, 3)), np.zeros(n))
    args = tuple(jnp.asarray(a) for a in args)
    ik, opt = resolve_method(ArmIKOptions(), robot.arm), SolverOptions()

    def in_lane(passes):
        def one(t, m, o, t0, w, p):
            return select_posture(t, m, o, t0, w, robot, small_table, "right", opt, ik, MM_RTOL, passes, p, reach)

        return jax.jit(jax.vmap(one))(*args)

    def differ(a, b):
        return np.any(np.asarray(a.status) != np.asarray(b.status)) or np.any(np.asarray(a.l0) != np.asarray(b.l0))

    ref = in_lane(PASSES)
    assert differ(ref, in_lane(1)) and differ(ref, in_lane(2))  # retries, and retries of retries, change answers

    def pooled(live, chunk, whole):
        fn = jax.jit(lambda a, lv: batch._pooled_passes(a, lv, robot, small_table, "right", opt, ik, MM_RTOL,
                                                        reach, chunk=chunk, whole_first=whole))  # fmt: skip
        return fn(args, live)

    fields = ("status", "theta", "lam", "l0", "kkt", "q_arm", "mm", "hand_error", "iterations")
    live = np.arange(n) % 5 != 0
    for whole in (False, True):  # first passes on the pool (the default) or all at once before it
        for chunk in (3, n):
            got = pooled(None, chunk, whole)
            for name in fields:
                np.testing.assert_allclose(np.asarray(getattr(got, name)), np.asarray(getattr(ref, name)), atol=1e-12,
                                           err_msg=f"{name}, steps of {chunk}, whole first pass {whole}")  # fmt: skip
        got = pooled(jnp.asarray(live), 3, whole)
        for name in fields:
            value = np.asarray(getattr(got, name))
            np.testing.assert_allclose(value[live], np.asarray(getattr(ref, name))[live], atol=1e-12, err_msg=name)
            never = rj.Status.MAX_ITER if name == "status" else 0
            assert np.all(value[~live] == never), name  # never solved
