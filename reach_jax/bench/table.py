"""``reach-jax bench table``: building the reach table g of eq. 2.3 (Fig. 3).

The table is one jitted, vmapped program over all (roll, pitch, yaw,
distance) cells (:func:`reach_jax.table.table_cell`: a search along each
cell's self-motion), called as :func:`reach_jax.table.build_table` calls it
(the arm's numbers folded into the program). Timed here: its compile
(``lower().compile()``) apart from the run over every cell, in chunks of
``chunk`` cells (the library's default 2,048 on the CPU; on an accelerator,
all cells in one call).
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax.bench.timing import environment, fmt_row, row_from_times
from reach_jax.robot import drc_hubo
from reach_jax.table import DEFAULT_ANGLES, DEFAULT_DISTANCES, TableOptions, grid_cells, spherical_triples, table_cell


def bench_table(distances=DEFAULT_DISTANCES, angles=DEFAULT_ANGLES, chunk: int | None = None, repeat: int = 3,
                hand: str = "right", log=print) -> dict:  # fmt: skip
    """Compile and build time of the reach table; ``chunk=None``: 2,048 on the CPU, every cell elsewhere."""
    robot = drc_hubo()
    arm = jax.tree_util.tree_map(lambda x: np.asarray(x, np.float32), robot.arm_for(hand))
    options = TableOptions(flips=spherical_triples(arm))
    rpy, ls = grid_cells(distances, angles)
    n = ls.shape[0]
    if chunk is None:
        chunk = 2048 if jax.default_backend() == "cpu" else n
    chunk = min(chunk, n)
    pad = (-n) % chunk
    rpy = jnp.asarray(np.concatenate([rpy, np.repeat(rpy[-1:], pad, 0)]))
    ls = jnp.asarray(np.concatenate([ls, np.repeat(ls[-1:], pad, 0)]))
    cell = jax.jit(lambda rpy, l: table_cell(rpy, l, arm, options))  # lanes: every operation elementwise
    t0 = time.perf_counter()
    compiled = cell.lower(rpy[:chunk], ls[:chunk]).compile()
    c = time.perf_counter() - t0

    def build():
        return [compiled(rpy[s : s + chunk], ls[s : s + chunk]) for s in range(0, n + pad, chunk)]

    jax.block_until_ready(build())
    times, mm = [], None
    for _ in range(max(repeat, 1)):
        t0 = time.perf_counter()
        out = build()
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
        mm = np.concatenate([np.asarray(o[0]) for o in out])[:n]
    reach = float(np.mean(mm > 0))
    row = row_from_times("reach table build", n, c, times, unit="cells/s", group="table",
                         note=f"chunks of {chunk}, {reach:.0%} reachable, max MM {mm.max():.4f}")  # fmt: skip
    log(fmt_row(row))
    log(f"    whole table: compile {c:.1f} s + build {row.median_s:.2f} s = {c + row.median_s:.1f} s")
    return {"env": environment(), "rows": [dataclasses.asdict(row)], "cells": n, "reachable_fraction": reach,
            "mm_max": float(mm.max()), "mm_finite": bool(np.all(np.isfinite(mm)))}  # fmt: skip
