"""Two program-shape choices of the pooled ``select_postures`` program, timed against each other in one process.

    python3 benchmarks/select_variants.py --batch 1000000 --save variants.json

The choices (issue 18, goal 4), each a 2 × 2 variant of the program that runs on an accelerator and under a
user's ``jit`` (``batch._pooled_passes``; DRC-Hubo, right hand, mm_des 0.04, float32, the random reachable
targets of ``reach-jax bench``):

- ``swivel_grid``: the swivel search's even sample as a loop of evaluations, or as one vectorised evaluation
  (``ArmIKOptions.swivel_grid``; "auto" picks "loop" on the CPU, "vector" elsewhere);
- ``whole_first``: the first pass on the pool in steps of N/8 lanes (the default), or on all N lanes at once before
  the pool (``_pooled_passes(whole_first=True)``, a second copy of the pass in the program).

Each variant is compiled ahead of time (``lower().compile()``, timed), then the variants run in turn ``--repeat``
times (``block_until_ready`` before each clock read), so a drift of the machine spreads over all of them. Every row
reports the valid share and the share of lanes whose status matches the first variant's.
"""

from __future__ import annotations

import argparse
import itertools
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


def variants(n: int, repeat: int = 5, log=print) -> list[dict]:
    dt = jnp.float32
    robot = rj.drc_hubo()
    r, tab = robot.astype(dt), rj.reach_table(robot, "right").astype(dt)
    T, _ = reachable_targets(robot, n, seed=1)
    lanes = (jnp.asarray(T, dt), jnp.full((n,), 0.04, dt), jnp.zeros((n, 3), dt), jnp.zeros((n, 3), dt),
             jnp.ones((n, 3), dt), jnp.zeros(n, dt))  # fmt: skip
    compiled, rows = {}, []
    for grid, whole in itertools.product(("loop", "vector"), (False, True)):
        ik = resolve_method(ArmIKOptions(swivel_grid=grid), r.arm)

        def run(args, ik=ik, whole=whole):
            return batch._pooled_passes(args, None, r, tab, "right", SolverOptions(), ik, selection.MM_RTOL, "band",
                                        whole_first=whole)  # fmt: skip

        t0 = time.perf_counter()
        compiled[(grid, whole)] = jax.jit(run).lower(lanes).compile()
        rows.append(dict(swivel_grid=grid, whole_first=whole, batch=n, compile_s=time.perf_counter() - t0))
    outs = {k: jax.block_until_ready(c(lanes)) for k, c in compiled.items()}  # warm-up
    times = {k: [] for k in compiled}
    for _ in range(repeat):
        for k, c in compiled.items():
            t0 = time.perf_counter()
            jax.block_until_ready(c(lanes))
            times[k].append(time.perf_counter() - t0)
    first = np.asarray(next(iter(outs.values())).status)
    for row, (k, ts) in zip(rows, times.items()):
        status = np.asarray(outs[k].status)
        row.update(run_s_min=min(ts), run_s_median=float(np.median(ts)), per_s=n / min(ts),
                   valid=float(np.mean(Status.is_ok(status))), same_status=float(np.mean(status == first)))  # fmt: skip
        log(f"swivel_grid={row['swivel_grid']:6s} whole_first={row['whole_first']!s:5s} batch {n:>10,}  compile "
            f"{row['compile_s']:6.2f} s  run {row['run_s_min'] * 1e3:9.3f} ms "
            f"(median {row['run_s_median'] * 1e3:.3f})  {row['per_s']:.3e} /s  valid {row['valid']:.2%}  "
            f"same status {row['same_status']:.2%}")  # fmt: skip
    return rows


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--batch", type=int, nargs="+", default=[100_000])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--save", help="write the rows as JSON here (checked before any work)")
    a = p.parse_args(argv)
    check_save(p, a.save)
    rows = [x for n in a.batch for x in variants(n, a.repeat)]
    save_json(a.save, {"rows": rows})
    return rows


if __name__ == "__main__":
    main()
