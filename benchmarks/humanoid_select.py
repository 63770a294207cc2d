"""``select_postures`` on a Menagerie humanoid (G1, Apollo), the two stages and the refinement of the lanes they miss.

On an arm without a spherical shoulder ``select_postures`` refines by default the lanes the two stages leave
without an answer (``refine="auto"`` is "failed"). This times the jitted program that runs on an accelerator and
under a user's ``jit`` (``select_batch``: compile and run apart, ``block_until_ready`` before each clock read)
with ``refine="off"`` and ``"failed"``, and reports the valid and refined shares beside each figure.

    python3 benchmarks/humanoid_select.py --robot g1 --batch 1000 10000 100000 --save g1_select.json

Targets: feasible by construction for the pelvis (``reach_jax.bench.targets.reachable_targets``, shoulder
distances 40–95 % of the table's longest), random orientation-free (zeros); mm_des 0.7 × the table's largest,
the removal's default. Needs the Menagerie models (``[humanoid]`` extra or MENAGERIE_ROOT).
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

import reach_jax as rj
from reach_jax.arm import ArmIKOptions, resolve_method
from reach_jax.batch import select_batch
from reach_jax.bench.targets import reachable_targets
from reach_jax.bench.timing import check_save, save_json, time_compiled
from reach_jax.refine import RefineOptions
from reach_jax.selection import MM_RTOL
from reach_jax.solver import SolverOptions


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robot", choices=("g1", "apollo"), default="g1")
    p.add_argument("--batch", type=int, nargs="+", default=[1000, 10_000])
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--refine", nargs="+", default=["off", "failed"], choices=("off", "failed", "all"))
    p.add_argument("--save", help="write the figures as JSON here (checked before any work)")
    a = p.parse_args(argv)
    check_save(p, a.save)

    from reach_jax import humanoid

    robot = getattr(humanoid, a.robot)()
    t0 = time.perf_counter()
    table = rj.reach_table(robot, "right", progress=False)
    table_s = time.perf_counter() - t0
    dt = jnp.float32
    mm_des = 0.7 * float(np.max(np.asarray(table.mm)))
    dmax = float(np.max(np.asarray(table.distances)))
    T_all, _ = reachable_targets(robot, max(a.batch), seed=1, l0=(0.4 * dmax, 0.95 * dmax))
    r, tab = robot.astype(dt), table.astype(dt)
    ik = resolve_method(ArmIKOptions(), robot.arm)
    rows = []
    print(f"{a.robot}: table {table_s:.1f} s (built or loaded), mm_des {mm_des:.4f}, {jax.devices()[0]}")
    for n in a.batch:
        fargs = (jnp.asarray(T_all[:n], dt), jnp.full((n,), mm_des, dt), jnp.zeros((n, 3), dt),
                 jnp.zeros((n, 3), dt), jnp.ones((n, 3), dt), jnp.zeros(n, dt), r, tab)  # fmt: skip
        for mode in a.refine:
            static = dict(hand="right", options=SolverOptions(), ik_options=ik, mm_rtol=MM_RTOL, reach="band",
                          refine=mode, refine_options=RefineOptions())  # fmt: skip
            compile_s, ts, out = time_compiled(select_batch, fargs, a.repeat, **static)
            st = np.asarray(out.status)
            row = dict(robot=a.robot, refine=mode, batch=n, compile_s=compile_s, median_s=float(np.median(ts)),
                       min_s=float(np.min(ts)), per_s=n / float(np.median(ts)),
                       valid=float(np.mean(rj.Status.is_ok(st))), refined=float(np.mean(st == rj.Status.REFINED)),
                       statuses=rj.Status.counts(st))  # fmt: skip
            rows.append(row)
            ms = row["median_s"] * 1e3
            print(f"  N={n:>8} refine={mode:<6} compile {compile_s:6.1f} s  run {ms:9.1f} ms ({row['per_s']:.3g}/s)"
                  f"  valid {row['valid']:.1%}  refined {row['refined']:.1%}", flush=True)  # fmt: skip
    res = {"robot": a.robot, "mm_des": mm_des, "table_s": table_s, "rows": rows}
    save_json(a.save, res)
    return res


if __name__ == "__main__":
    main()
