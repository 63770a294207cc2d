"""Where one pass of ``select_postures`` spends its time: each stage timed alone on the same targets.

``python benchmarks/posture_stages.py [--batch N ...] [--dtype float32] [--repeat 3] [--swivel-grid auto]
[--save out.json]``

Stages (DRC-Hubo, right hand, mm_des 0.04, random reachable targets of ``reach-jax bench``): the whole
pooled query (``select_batch``), one first pass and one retry pass (``batch._pass_batch``), the pelvis solve
(``solve_pelvis_batch`` at the first pass's l0), the arm stage alone (the closed-form swivel search at the
first pass's pelvis posture) and the nearest-distance search that only retries read. Compile and run apart:
the first call, then the least of ``--repeat`` calls, each ended by ``block_until_ready``. Figures:
benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import reach_jax as rj
from reach_jax import batch, selection
from reach_jax.arm import ArmIKOptions, resolve_method
from reach_jax.bench.posture import reachable_targets
from reach_jax.bench.timing import check_save, save_json
from reach_jax.solver import SolverOptions
from reach_jax.status import Status


def _timed(fn, repeat):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        runs.append(time.perf_counter() - t0)
    return out, first - min(runs), min(runs)


def stages(n: int, dtype: str = "float32", repeat: int = 3, log=print, swivel_grid: str = "auto") -> list[dict]:
    dt = jnp.dtype(dtype)
    robot = rj.drc_hubo()
    r, tab = robot.astype(dt), rj.reach_table(robot, "right").astype(dt)
    ik, opt = resolve_method(ArmIKOptions(swivel_grid=swivel_grid), robot.arm), SolverOptions()
    T, _ = reachable_targets(robot, n, seed=1)
    lanes = (jnp.asarray(T, dt), jnp.full((n,), 0.04, dt), jnp.zeros((n, 3), dt), jnp.zeros((n, 3), dt),
             jnp.ones((n, 3), dt), jnp.zeros(n, dt))  # fmt: skip
    st = (r, tab, "right", opt, ik, selection.MM_RTOL, "band")
    rows = []

    def row(name, fn, note=lambda out: ""):
        out, compile_s, run_s = _timed(fn, repeat)
        note = note(out)
        rows.append(dict(stage=name, batch=n, compile_s=compile_s, run_s=run_s, per_s=n / run_s, note=note))
        log(f"{name:42s} batch {n:>10,}  compile {compile_s:6.2f} s  run {run_s * 1e3:9.3f} ms  {n / run_s:.3e} /s  "
            f"{note}")  # fmt: skip
        return out

    row("select_postures (pooled passes)", lambda: batch.select_batch(*lanes, *st[:6]),
        lambda out: f"valid {np.mean(Status.is_ok(np.asarray(out.status))):.1%}")  # fmt: skip
    sol, _ = row("one first pass", lambda: batch._pass_batch(*lanes, lanes[1], jnp.zeros(n, dt), *st),
                 lambda out: f"unsettled after it {np.mean(~np.asarray(out[1][2])):.1%}")  # fmt: skip
    row("one retry pass (with the nearest distance)", lambda: batch._pass_batch(*lanes, lanes[1], jnp.full(n, 0.1, dt),
                                                                                *st))  # fmt: skip
    l0 = jnp.asarray(np.asarray(sol.l0), dt)
    row("pelvis solve", lambda: batch.solve_pelvis_batch(lanes[0], l0, lanes[3], lanes[4], lanes[5], r, "right", opt))
    th = jnp.nan_to_num(jnp.asarray(np.asarray(sol.theta), dt))
    arm = jax.jit(jax.vmap(lambda t, th, o, l: selection._arm(t, th, o, l, tab, r, "right", ik)))
    row("arm stage (closed-form swivel search)", lambda: arm(lanes[0], th, lanes[2], l0))
    near = jax.jit(jax.vmap(lambda t: selection.nearest_distance(t, r, "right")))
    row("nearest distance (retries only)", lambda: near(lanes[0]))
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batch", type=int, nargs="+", default=[100_000])
    p.add_argument("--dtype", default="float32", choices=("float32", "float64"))
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--swivel-grid", default="auto", choices=("auto", "loop", "vector"), help="ArmIKOptions.swivel_grid")
    p.add_argument("--save", help="write the rows as JSON to this file")
    a = p.parse_args(argv)
    check_save(p, a.save)
    rows = [x for n in a.batch for x in stages(n, a.dtype, a.repeat, swivel_grid=a.swivel_grid)]
    save_json(a.save, {"rows": rows})
    return rows


if __name__ == "__main__":
    main()
