"""``reach-jax bench posture``: throughput of the reduced and full posture solves, with peers.

Figures are timed the way the README's table says: compile time apart
(``lower(...).compile()``), one warm-up call, then ``repeat`` timed calls each
ended by ``block_until_ready``; the median and the spread (min–max) are
reported with the device, versions, dtype and batch size. Peers run in the
same process on the same targets:

* ``slsqp``: a SciPy SLSQP loop over the targets (what a user would write);
* ``naive``: jit(vmap) of the same unbounded LM with ``jnp.linalg.solve`` and
  ``jax.jacfwd`` of the autodiff KKT residual (the generic JAX version the
  hand-unrolled solver is measured against).
"""

from __future__ import annotations

import dataclasses
import platform
import statistics
import time
from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax.kinematics import shoulder_position
from reach_jax.posture import kkt_residual
from reach_jax.robot import HumanoidModel, drc_hubo
from reach_jax.selection import _select_batch, _solve_pelvis_batch, solve_pelvis
from reach_jax.solver import SolverOptions
from reach_jax.status import Status


def reachable_targets(robot: HumanoidModel, n: int, seed: int = 0, hand: str = "right", l0=(0.35, 0.70)):
    """(targets (n, 3), l0 (n,)) feasible by construction: T = P(Θ*) + l0·u for Θ* inside the bounds."""
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(robot.theta_min, np.float64), np.asarray(robot.theta_max, np.float64)
    theta = rng.uniform(lo, hi, size=(n, 3))
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    dist = rng.uniform(*l0, size=n)
    P = np.asarray(shoulder_position(jnp.asarray(theta), robot.astype(jnp.float32), hand), np.float64)
    return P + dist[:, None] * u, dist


def _time(fn, args, repeat: int, **static):
    """(compile seconds, run seconds per repeat, output) of jitted ``fn`` on ``args``."""
    t0 = time.perf_counter()
    compiled = fn.lower(*args, **static).compile()
    compile_s = time.perf_counter() - t0
    out = compiled(*args)
    jax.block_until_ready(out)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = compiled(*args)
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
    return compile_s, times, out


def _time_eager(fn, repeat: int):
    """(run seconds per repeat after one warm-up call, output, warm-up seconds) of an eager ``fn()``.

    The warm-up includes any compilation, so its time is the "first call" figure.
    """
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
    return times, out, first


def _naive_solver(max_iter: int, damping: float):
    """The generic jit(vmap) LM peer: autodiff residual, jacfwd, jnp.linalg.solve, no bounds."""

    def one(T, l0, theta0, weights, robot):
        def body(_, Q):
            h = kkt_residual(Q, T, l0, theta0, weights, robot, "right")
            J = jax.jacfwd(kkt_residual)(Q, T, l0, theta0, weights, robot, "right")
            A = J.T @ J + damping * jnp.eye(4, dtype=Q.dtype)
            return Q + jnp.linalg.solve(A, -J.T @ h)

        Q = jax.lax.fori_loop(0, max_iter, body, jnp.concatenate([theta0, jnp.zeros(1, theta0.dtype)]))
        return Q[:3]

    return jax.jit(jax.vmap(one, in_axes=(0, 0, 0, 0, None)))


def _slsqp(targets, l0, robot: HumanoidModel):
    from scipy.optimize import minimize

    d12, lb, t01 = -float(robot.d12), float(robot.lb), float(robot.theta01)
    bounds = list(zip(np.asarray(robot.theta_min, np.float64), np.asarray(robot.theta_max, np.float64)))

    def P(t):
        s2, c2, s3, c3 = np.sin(t[1]), np.cos(t[1]), np.sin(t[2]), np.cos(t[2])
        return np.array([lb * s2 - d12 * c2 * s3, d12 * c3, t[0] + t01 + lb * c2 + d12 * s2 * s3])

    out = []
    for T, l in zip(targets, l0):
        res = minimize(
            lambda t: float(t @ t),
            np.zeros(3),
            jac=lambda t: 2 * t,
            method="SLSQP",
            bounds=bounds,
            constraints=[{"type": "eq", "fun": lambda t, T=T, l=l: float(np.sum((T - P(t)) ** 2) - l * l)}],
            options={"ftol": 1e-10, "maxiter": 200},
        )
        out.append(res.x)
    return np.array(out)


@dataclasses.dataclass
class Row:
    name: str
    batch: int
    compile_s: float | None
    median_s: float
    min_s: float
    max_s: float
    per_s: float
    note: str = ""


def environment() -> dict:
    dev = jax.devices()[0]
    try:
        import mujoco

        mj = mujoco.__version__
    except ImportError:
        mj = None
    return {
        "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}",
        "device_count": jax.device_count(),
        "cpu": platform.processor() or platform.machine(),
        "jax": jax.__version__,
        "mujoco": mj,
        "python": platform.python_version(),
    }


def bench_posture(
    batches=(1, 1_000, 100_000, 1_000_000),
    full_batches=(1, 1_000),
    dtype: str = "float32",
    repeat: int = 5,
    slsqp_n: int = 100,
    naive_batch: int = 100_000,
    table=None,
    log=print,
) -> dict:
    """Run the posture benchmark; return {"env", "rows", "ratios", "agreement"}."""
    dt = jnp.dtype(dtype)
    robot = drc_hubo()
    r = robot.astype(dt)
    opts = SolverOptions()
    rows: list[Row] = []
    big = max((*batches, *full_batches))
    T_all, l0_all = reachable_targets(robot, big, seed=1)

    def args_for(n):
        return (
            jnp.asarray(T_all[:n], dt),
            jnp.asarray(l0_all[:n], dt),
            jnp.zeros((n, 3), dt),
            jnp.ones((n, 3), dt),
        )

    last = None
    for n in batches:
        # The public entry point: first start for every lane, the fallback start for the failed ones.
        args = args_for(n)
        c, _, _ = _time(
            _solve_pelvis_batch, (*args, jnp.zeros(n, dt), r), 0, hand="right", options=replace(opts, starts=1)
        )
        ts, out, _ = _time_eager(lambda a=args: solve_pelvis(*a, robot=r, options=opts), repeat)
        med = statistics.median(ts)
        ok = float(np.mean(Status.is_ok(out.status)))
        rows.append(Row("solve_pelvis", n, c, med, min(ts), max(ts), n / med, f"ok {ok:.1%}"))
        log(_fmt(rows[-1]))
        last = (n, out)

    # The paper's single start from Θ0 with a shorter budget: faster, fewer lanes converge.
    fast = SolverOptions(starts=1, max_iter=8)
    n = max(batches)
    c, ts, out = _time(_solve_pelvis_batch, (*args_for(n), jnp.zeros(n, dt), r), repeat, hand="right", options=fast)
    med = statistics.median(ts)
    ok = float(np.mean(Status.is_ok(out.status)))
    rows.append(Row("solve_pelvis 1 start/8 it", n, c, med, min(ts), max(ts), n / med, f"ok {ok:.1%}"))
    log(_fmt(rows[-1]))

    if naive_batch:
        n = min(naive_batch, big)
        args = args_for(n)
        naive = _naive_solver(opts.max_iter, opts.damping)
        c, ts, _ = _time(naive, (*args, r), repeat)
        med = statistics.median(ts)
        rows.append(
            Row("naive jit(vmap) LM", n, c, med, min(ts), max(ts), n / med, "jnp.linalg.solve, jacfwd, no bounds")
        )
        log(_fmt(rows[-1]))

    agreement = None
    if slsqp_n:
        n = min(slsqp_n, big)
        t0 = time.perf_counter()
        ref = _slsqp(T_all[:n], l0_all[:n], robot)
        el = time.perf_counter() - t0
        rows.append(Row("scipy SLSQP loop", n, None, el, el, el, n / el, "float64"))
        log(_fmt(rows[-1]))
        out = last[1]
        ok = Status.is_ok(out.status[:n])
        mine = np.asarray(out.theta[:n], np.float64)
        dev = np.max(np.abs(mine - ref), axis=1)
        same = ok & (dev < 1e-3)  # both found the same local minimum
        f_mine, f_ref = np.sum(mine**2, axis=1), np.sum(ref**2, axis=1)
        agreement = {
            "lanes": int(ok.sum()),
            "same_minimum": int(same.sum()),
            "max_abs_dtheta": float(dev[same].max()) if same.any() else None,
            "other_minimum_reach_jax_lower": int((ok & ~same & (f_mine < f_ref)).sum()),
            "other_minimum_slsqp_lower": int((ok & ~same & (f_mine >= f_ref)).sum()),
        }
        log(
            f"  agreement with SLSQP: {agreement['same_minimum']}/{n} lanes at the same minimum, max |Δθ| "
            f"{agreement['max_abs_dtheta']:.2e}; different local minima: reach_jax lower on "
            f"{agreement['other_minimum_reach_jax_lower']}, SLSQP lower on {agreement['other_minimum_slsqp_lower']}"
        )

    if full_batches:
        from reach_jax.arm import ArmIKOptions
        from reach_jax.table import reach_table

        tab = (table if table is not None else reach_table(robot, "right")).astype(dt)
        for n in full_batches:
            T, _, th0, w = args_for(n)
            mm = jnp.full((n,), 0.04, dt)
            rpy = jnp.zeros((n, 3), dt)
            fargs = (T, mm, rpy, th0, w, jnp.zeros(n, dt), r, tab)
            static = dict(hand="right", options=opts, ik_options=ArmIKOptions(), mm_rtol=0.02)
            c, ts, out = _time(_select_batch, fargs, repeat, **static)
            med = statistics.median(ts)
            ok = float(np.mean(Status.is_ok(out.status)))
            rows.append(Row("select_postures (full)", n, c, med, min(ts), max(ts), n / med, f"ok {ok:.1%}"))
            log(_fmt(rows[-1]))

    ratios = {}
    mine = [[r for r in rows if r.name == nm][-1] for nm in ("solve_pelvis", "solve_pelvis 1 start/8 it")]
    for name in ("scipy SLSQP loop", "naive jit(vmap) LM"):
        peer = [row for row in rows if row.name == name]
        for m in mine if peer else []:
            ratios[f"{m.name}@{m.batch} / {name}"] = m.per_s / peer[0].per_s
    for k, v in ratios.items():
        log(f"  ratio {k}: {v:,.0f}x")
    return {"env": environment(), "dtype": dtype, "rows": [dataclasses.asdict(r) for r in rows], "ratios": ratios,
            "agreement": agreement}  # fmt: skip


def _fmt(row: Row) -> str:
    comp = f"compile {row.compile_s:6.2f} s" if row.compile_s is not None else "compile      -  "
    return (
        f"  {row.name:<26} batch {row.batch:>9,}  {comp}  run {row.median_s * 1e3:10.3f} ms "
        f"[{row.min_s * 1e3:.3f}–{row.max_s * 1e3:.3f}]  {row.per_s:14,.0f} /s  {row.note}"
    )
