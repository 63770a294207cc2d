"""``reach-jax bench posture`` and ``bench full``: the pelvis solve and the full posture, with peers.

On the same feasible targets (:func:`~reach_jax.bench.targets.reachable_targets`)
and in the same process:

* ``solve_pelvis`` (the public entry point: one start for every lane, the
  fallback start on the failed lanes only) over batch sizes, for the scaling
  figure; and the paper's single start with 8 iterations at the largest batch;
* the peers of :mod:`reach_jax.bench.peers`, each timed on its own batches and
  checked for agreement with reach_jax on the targets it was timed on:
  a SciPy SLSQP loop, SciPy ``least_squares`` on the KKT system, optimistix's
  LM vmapped, a naive jit(vmap) LM, and brute-force sampling at several grid
  densities (its accuracy against its cost);
* the floor (:mod:`reach_jax.bench.floor`): flops and bytes of the single-start
  program against the device's measured matmul and copy ceilings.

``bench full`` times :func:`reach_jax.select_postures` (table lookup + pelvis
+ 7-DOF arm IK + manipulability check) the same way.
"""

from __future__ import annotations

import dataclasses
from dataclasses import replace

import jax.numpy as jnp
import numpy as np

from reach_jax.batch import host_fallback, host_fallback_for, select_batch, solve_pelvis, solve_pelvis_batch
from reach_jax.bench import peers as P
from reach_jax.bench.targets import reachable_targets
from reach_jax.bench.timing import Row, environment, fmt_row, row_from_times, time_compiled, time_eager, time_host
from reach_jax.robot import drc_hubo
from reach_jax.selection import MM_RTOL
from reach_jax.solver import SolverOptions
from reach_jax.status import Status

FAST = SolverOptions(starts=1, max_iter=8)
"""The paper's single start from Θ0 with a shorter budget: faster, fewer lanes converge."""


@dataclasses.dataclass(frozen=True)
class PeerPlan:
    """How large each peer's run is (0 or () skips it).

    The SciPy loops cost the same per target at any batch, so they run once;
    the JAX peers run at several batches for the scaling plot.
    """

    slsqp: int = 100
    least_squares: int = 100
    optimistix: tuple[int, ...] = (1, 1_000, 10_000)
    naive: tuple[int, ...] = (1, 1_000, 100_000)
    brute_batch: int = 10_000
    brute_densities: tuple[int, ...] = (16, 64, 256)

    @classmethod
    def quick(cls) -> PeerPlan:
        return cls(slsqp=8, least_squares=8, optimistix=(64,), naive=(64,), brute_batch=64, brute_densities=(16, 32))


def _args(T, l0, n, dt):
    return (jnp.asarray(T[:n], dt), jnp.asarray(l0[:n], dt), jnp.zeros((n, 3), dt), jnp.ones((n, 3), dt))


def bench_posture(
    batches=(1, 1_000, 100_000, 1_000_000),
    dtype: str = "float32",
    repeat: int = 5,
    plan: PeerPlan = PeerPlan(),
    floor: bool = True,
    quick_floor: bool = False,
    log=print,
) -> dict:
    """The reduced solve and its peers; return {"env", "dtype", "rows", "ratios", "agreement", "floor"}.

    Agreement is measured on the targets each peer was timed on, against
    reach_jax's answers for the same targets (from the largest batch's run).
    """
    dt = jnp.dtype(dtype)
    robot = drc_hubo()
    r = robot.astype(dt)
    opts = SolverOptions()
    rows: list[Row] = []
    peer_n = max((plan.slsqp, plan.least_squares, *plan.optimistix, *plan.naive, plan.brute_batch, 0))
    big = max((*batches, peer_n))
    T_all, l0_all = reachable_targets(robot, big, seed=1)

    def add(row: Row) -> Row:
        row.group = row.group or "posture"
        rows.append(row)
        log(fmt_row(row))
        return row

    ref = None  # reach_jax's answer on the first `big` targets
    for n in batches:
        args = _args(T_all, l0_all, n, dt)
        first = replace(opts, starts=1) if host_fallback_for(opts) else opts  # the program solve_pelvis runs first
        c, _, _ = time_compiled(solve_pelvis_batch, (*args, jnp.zeros(n, dt), r), 0, hand="right", options=first)
        ts, out, _ = time_eager(lambda a=args: solve_pelvis(*a, robot=r, options=opts), repeat)
        ok = float(np.mean(Status.is_ok(out.status)))
        add(row_from_times("solve_pelvis", n, c, ts, note=f"ok {ok:.1%}"))
        if ref is None or n > ref[0]:
            ref = (n, out)
    if ref[0] < peer_n:  # the peers need reach_jax's answers on all of their targets
        ref = (peer_n, solve_pelvis(*_args(T_all, l0_all, peer_n, dt), robot=r, options=opts))
    ref_theta = np.asarray(ref[1].theta, np.float64)
    ref_ok = np.asarray(Status.is_ok(ref[1].status))
    ref_interior = np.asarray(ref[1].status) == Status.CONVERGED

    n = max(batches)
    fast_args = (*_args(T_all, l0_all, n, dt), jnp.zeros(n, dt), r)
    c, ts, out = time_compiled(solve_pelvis_batch, fast_args, repeat, hand="right", options=FAST)
    ok = float(np.mean(Status.is_ok(out.status)))
    fast_row = add(row_from_times("solve_pelvis 1 start/8 it", n, c, ts, note=f"ok {ok:.1%}"))
    # The default options' jitted core alone: both starts in every lane, no eager checks or host transfers.
    c, ts, out = time_compiled(solve_pelvis_batch, fast_args, repeat, hand="right", options=opts)
    ok = float(np.mean(Status.is_ok(out.status)))
    add(row_from_times("jitted core, 2 starts in-lane", n, c, ts, note=f"ok {ok:.1%}, no eager boundary"))

    agreement = {}
    th0 = np.zeros(3)
    w = np.ones(3)

    lo, hi = np.asarray(robot.theta_min, np.float64), np.asarray(robot.theta_max, np.float64)

    def in_bounds(theta):
        theta = np.asarray(theta, np.float64)
        return np.all(np.isfinite(theta) & (theta >= lo - 1e-6) & (theta <= hi + 1e-6), axis=1)

    def agree(name, m, theta, ok_peer, interior_only=False, tol=1e-3):
        """Agreement on the m targets timed; unbounded peers against reach_jax's interior (CONVERGED) lanes."""
        mine_ok = (ref_interior if interior_only else ref_ok)[:m]
        theta = np.asarray(theta, np.float64)
        a = P.agreement(ref_theta[:m], mine_ok, theta, np.asarray(ok_peer, bool), th0, w, tol=tol)
        agreement[name] = a
        log(f"    agreement ({m} targets): {_fmt_agree(a)}")

    if plan.slsqp:
        m = plan.slsqp
        P.slsqp_loop(T_all[:1], l0_all[:1], robot)  # warm-up: imports and SciPy's first-call set-up
        ts, theta = time_host(lambda: P.slsqp_loop(T_all[:m], l0_all[:m], robot))
        add(row_from_times("scipy SLSQP loop", m, None, ts, note="float64, bounds", peer=True))
        agree("scipy SLSQP loop", m, theta, np.ones(m, bool))
    if plan.least_squares:
        m = plan.least_squares
        P.least_squares_loop(T_all[:1], l0_all[:1], robot)  # warm-up
        ts, (theta, _, okp) = time_host(lambda: P.least_squares_loop(T_all[:m], l0_all[:m], robot))
        add(row_from_times("scipy least_squares (KKT)", m, None, ts, note="float64, LM, no bounds", peer=True))
        agree("scipy least_squares (KKT)", m, theta, okp, interior_only=True)
    if plan.optimistix:
        if not P.has_optimistix():
            log("    optimistix not installed (pip install 'reach_jax[bench]'): peer skipped")
        else:
            tol = 1e-8 if dt == jnp.float64 else 1e-6  # as tight as the dtype allows, like reach_jax's own test
            fn = P.optimistix_lm(max_iter=256, rtol=tol, atol=tol)
            for m in plan.optimistix:
                c, ts, (theta, okp) = time_compiled(fn, (*_args(T_all, l0_all, m, dt), r), repeat)
                add(row_from_times("optimistix LM, vmapped", m, c, ts, note="same residual, no bounds", peer=True))
            agree("optimistix LM, vmapped", m, theta, okp, interior_only=True)
    if plan.naive:
        fn = P.naive_lm(opts.max_iter, opts.damping)
        for m in plan.naive:
            c, ts, theta = time_compiled(fn, (*_args(T_all, l0_all, m, dt), r), repeat)
            add(row_from_times("naive jit(vmap) LM", m, c, ts, note="jacfwd, jnp.linalg.solve, no bounds", peer=True))
        agree("naive jit(vmap) LM", m, theta, in_bounds(theta), interior_only=True)
    brute = []
    if plan.brute_batch and plan.brute_densities:
        m = plan.brute_batch
        for k in plan.brute_densities:
            fn = P.brute_force(r, k, k)
            c, ts, (theta, okp) = time_compiled(fn, _args(T_all, l0_all, m, dt), repeat)
            d2, d3 = P.brute_force_spacing(robot, k, k)
            name = f"brute force {k}x{k}"
            add(row_from_times(name, m, c, ts, note=f"grid {np.rad2deg(d2):.2g}°×{np.rad2deg(d3):.2g}°", peer=True))
            agree(name, m, theta, okp, tol=3 * max(d2, d3))
            a = agreement[name]
            brute.append((k, rows[-1].per_s, a))
        matched = _matched_brute(brute, agreement.get("scipy SLSQP loop"), fast_row.per_s)
        if matched:
            agreement["brute force at matched accuracy"] = matched
            log(f"    brute force at reach_jax's accuracy: {matched['note']}")

    ratios = _ratios(rows)
    for k, v in ratios.items():
        log(f"  ratio {k}: {v:,.3g}x")
    fl = None
    if floor:
        fn = lambda *a: solve_pelvis_batch(*a, hand="right", options=FAST)  # noqa: E731
        fl = _floor_of(f"solve_pelvis 1 start/{FAST.max_iter} it", fn, fast_args, fast_row.median_s, n, dt,
                       quick_floor, log)  # fmt: skip
    return {"env": environment(), "dtype": dtype, "rows": [dataclasses.asdict(x) for x in rows], "ratios": ratios,
            "agreement": agreement, "floor": fl}  # fmt: skip


def _fmt_agree(a: dict) -> str:
    s = f"{a['same_minimum']}/{a['both_ok']} lanes valid for both at the same minimum"
    if a.get("max_abs_dtheta") is not None:
        s += f", |Δθ| median {a['median_abs_dtheta']:.2e}, max {a['max_abs_dtheta']:.2e}"
    if a["ok_only_reach_jax"] or a["ok_only_peer"]:
        s += f"; valid for reach_jax only {a['ok_only_reach_jax']}, for the peer only {a['ok_only_peer']}"
    mine, peer = a["other_minimum_reach_jax_lower"], a["other_minimum_peer_lower"]
    if mine or peer:
        s += f"; at other minima: reach_jax lower on {mine}, the peer on {peer}"
    return s


def _matched_brute(brute, slsqp_agree, fast_per_s):
    """Extrapolate the brute-force grid to a given accuracy (error ∝ spacing, cost ∝ k²).

    Two accuracies: reach_jax's own (its max |Δθ| against float64 SLSQP at the
    same minimum), and 1e-3 rad (0.06°), coarser than any joint encoder matters.
    """
    pts = [(k, per_s, a["median_abs_dtheta"]) for k, per_s, a in brute if a.get("median_abs_dtheta")]
    if not pts:
        return None
    k, per_s, err = pts[-1]
    out = {"from_grid": k, "median_abs_dtheta_at_grid": err}
    goals = {"1e-3 rad": 1e-3}
    if slsqp_agree and slsqp_agree.get("max_abs_dtheta") is not None:
        goals["reach_jax's accuracy"] = max(slsqp_agree["max_abs_dtheta"], 1e-7)
    notes = []
    for label, acc in goals.items():
        k_match = k * err / acc
        per_s_match = per_s * (k / k_match) ** 2
        out[label] = {"accuracy_rad": acc, "k": float(k_match), "targets_per_s": float(per_s_match),
                      "reach_jax_single_start_over_it": fast_per_s / per_s_match}  # fmt: skip
        notes.append(f"{label} ({acc:.1e} rad): ~{k_match:,.0f}² points, ~{per_s_match:.3g} targets/s, "
                     f"{fast_per_s / per_s_match:.3g}× slower than reach_jax's single start")  # fmt: skip
    out["note"] = f"extrapolated from {k}² (median error {err:.2e}, error ∝ spacing): " + "; ".join(notes)
    return out


def _ratios(rows: list[Row]) -> dict:
    """reach_jax's throughput over each peer's: reach_jax (the default) at its largest batch, the peer at its best
    batch; and the single start over the SLSQP loop (the goal of issue 7)."""
    out = {}
    cand = [x for x in rows if x.name == "solve_pelvis"]
    m = max(cand, key=lambda x: x.batch) if cand else None
    for peer in sorted({x.name for x in rows if x.peer}) if m else ():
        best = max((x for x in rows if x.name == peer), key=lambda x: x.per_s)
        out[f"{m.name}@{m.batch} / {peer}@{best.batch}"] = m.per_s / best.per_s
    fast = [x for x in rows if x.name == "solve_pelvis 1 start/8 it"]
    slsqp = [x for x in rows if x.name == "scipy SLSQP loop"]
    if fast and slsqp:
        out[f"{fast[0].name}@{fast[0].batch} / {slsqp[0].name}@{slsqp[0].batch}"] = fast[0].per_s / slsqp[0].per_s
    return out


def _floor_of(name: str, fn, args, measured_s: float, n: int, dt, quick: bool, log) -> dict:
    """Flops and bytes of ``fn(*args)`` against the device's ceilings (issue 7, part 4).

    Never costs the figures already taken: an error becomes ``{"error": ...}``, which ``suite.check`` reports.
    """
    from reach_jax.bench import floor as F
    from reach_jax.bench.opcount import count_ops

    try:
        count = count_ops(fn, *args)
        ceil = F.device_ceilings(str(jnp.dtype(dt)), quick=quick)
        res = {"count": dataclasses.asdict(count), "ceilings": ceil, **F.floor(count, ceil, measured_s, n)}
        log(F.fmt_floor(f"{name} @{n:,}", res))
    except Exception as e:  # noqa: BLE001
        res = {"error": f"{type(e).__name__}: {e}"}
        log(f"    floor not computed: {res['error']}")
    return res


# ----------------------------------------------------------------------------- full posture


REFINE_MAX_BATCH = {"failed": 100_000, "all": 1_000}
"""The largest batch ``bench full`` refines per mode: "all" runs the refinement (9 starts × 45 LM steps) in
every lane, ~10 ms a lane on the 2-core CPU."""


def _refine_rows(batches, robot, r, tab, T_all, dt, repeat, log) -> list[Row]:
    """The joint refinement beside the two stages (goal 9): valid share and median displacement Σθ² of the
    valid lanes, for ``refine="failed"`` and ``"all"`` (band), as ``select_postures`` runs them here."""
    from reach_jax.arm import ArmIKOptions, resolve_method
    from reach_jax.batch import select_postures
    from reach_jax.refine import RefineOptions

    rows = []
    for mode in ("failed", "all"):
        for n in [b for b in batches if b <= REFINE_MAX_BATCH[mode]]:
            T = np.asarray(T_all[:n], dt)
            if host_fallback():
                ts, out, first = time_eager(lambda T=T, m=mode: select_postures(T, 0.04, robot, table=tab, refine=m),
                                            repeat)  # fmt: skip
                # no compile where no lane needed the refinement (first − fastest is then timing noise)
                compile_s, label = max(first - min(ts), 0.0), f"select_postures (full, refine={mode}) eager"
            else:
                ik = resolve_method(ArmIKOptions(), robot.arm)
                static = dict(hand="right", options=SolverOptions(), ik_options=ik, mm_rtol=MM_RTOL, reach="band",
                              refine=mode, refine_options=RefineOptions())  # fmt: skip
                fargs = (jnp.asarray(T), jnp.full((n,), 0.04, dt), jnp.zeros((n, 3), dt), jnp.zeros((n, 3), dt),
                         jnp.ones((n, 3), dt), jnp.zeros(n, dt), r, tab)  # fmt: skip
                compile_s, ts, out = time_compiled(select_batch, fargs, repeat, **static)
                label = f"select_postures (full, refine={mode})"
            st = np.asarray(out.status)
            ok = np.asarray(Status.is_ok(st))
            disp = np.sum(np.asarray(out.theta)[ok] ** 2, axis=-1)
            note = (f"ok {ok.mean():.1%}, refined {np.mean(st == Status.REFINED):.1%}, median displacement "
                    f"{np.median(disp):.3g}" if ok.any() else "ok 0%")  # fmt: skip
            rows.append(row_from_times(label, n, compile_s, ts, note=note, group="full"))
            log(fmt_row(rows[-1]))
    return rows


def bench_full(batches=(1, 1_000), dtype: str = "float32", repeat: int = 5, table=None, floor: bool = True,
               quick_floor: bool = False, log=print) -> dict:  # fmt: skip
    """``select_postures`` (table lookup + pelvis + 7-DOF arm IK + manipulability) per batch size.

    Both ways of using the table's distance side by side: the band (the default) and the paper's
    equality (``reach="paper"``), each with its valid share and the median pelvis displacement
    Σ θ_i² of its valid lanes (unit weights, Θ0 = 0).
    """
    from reach_jax.arm import ArmIKOptions, resolve_method
    from reach_jax.batch import select_postures
    from reach_jax.table import reach_table

    dt = jnp.dtype(dtype)
    robot = drc_hubo()
    r = robot.astype(dt)
    tab = (table if table is not None else reach_table(robot, "right")).astype(dt)
    T_all, _ = reachable_targets(robot, max(batches), seed=1)
    rows, last = [], None
    for reach in ("band", "paper"):
        ik = resolve_method(ArmIKOptions(), robot.arm)  # what select_postures runs: "swivel" on DRC-Hubo
        static = dict(hand="right", options=SolverOptions(), ik_options=ik, mm_rtol=MM_RTOL, reach=reach)
        for n in batches:
            fargs = (jnp.asarray(T_all[:n], dt), jnp.full((n,), 0.04, dt), jnp.zeros((n, 3), dt),
                     jnp.zeros((n, 3), dt), jnp.ones((n, 3), dt), jnp.zeros(n, dt), r, tab)  # fmt: skip
            c, ts, out = time_compiled(select_batch, fargs, repeat, **static)
            ok = np.asarray(Status.is_ok(out.status))
            err = np.asarray(out.hand_error)[ok]
            disp = np.sum(np.asarray(out.theta)[ok] ** 2, axis=-1)
            note = (f"ok {ok.mean():.1%}, max hand error {err.max() * 1e3:.2g} mm, median displacement "
                    f"{np.median(disp):.3g}" if ok.any() else "ok 0%")  # fmt: skip
            name = "select_postures (full)" if reach == "band" else "select_postures (full, reach=paper)"
            rows.append(row_from_times(name, n, c, ts, note=note, group="full"))
            log(fmt_row(rows[-1]))
            if reach == "band":
                last = (fargs, rows[-1], n, static)
            if host_fallback():  # what select_postures runs on the CPU: retries for the unsettled lanes only
                T = np.asarray(T_all[:n], dt)
                ts, out, first = time_eager(
                    lambda T=T, k=reach: select_postures(T, 0.04, robot, table=tab, reach=k), repeat
                )
                ok = np.asarray(Status.is_ok(out.status))
                label, note = f"{name} eager, CPU retries", f"ok {ok.mean():.1%}"
                rows.append(row_from_times(label, n, first - min(ts), ts, note=note, group="full"))
                log(fmt_row(rows[-1]))
    rows += _refine_rows(batches, robot, r, tab, T_all, dt, repeat, log)
    fl = None
    if floor:
        fargs, row, n, static = last
        fn = lambda *a: select_batch(*a, **static)  # noqa: E731
        fl = _floor_of("select_postures", fn, fargs, row.median_s, n, dt, quick_floor, log)
    return {"env": environment(), "dtype": dtype, "rows": [dataclasses.asdict(x) for x in rows], "floor": fl}
