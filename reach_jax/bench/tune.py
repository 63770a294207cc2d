"""``reach-jax bench tune``: gradient gain tuning of the balance controller (the defaults of ``reach-jax tune``).

:func:`reach_jax.balance.tune.tune` compiles the forward-mode gradient
(``jax.jacfwd`` over 12 log-parameters) of the mean scenario loss through the
MJX rollout once, then takes ``steps`` adam steps. Both are timed here, apart:
the compile, and the steps (s per step; steps/s). The goal of issue 7 is the
whole run (compile + steps) in ≤ 60 s on the CPU.
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from reach_jax.balance import model, scenario
from reach_jax.balance import tune as T
from reach_jax.bench.timing import environment, fmt_row, row_from_times


def bench_tune(train: int = 6, duration: float = 1.0, steps: int = 20, seed: int = 0, log=print) -> dict:
    """Time ``tune`` on ``train`` random scenarios of ``duration`` s for ``steps`` adam steps."""
    sim = model.make_sim()
    scs = scenario.random_scenarios(jax.random.key(seed), train, duration)
    res = T.tune(sim, scs, steps=steps, duration=duration, progress=False)
    done = len(res.history)
    per_step = res.seconds / max(done, 1)
    hist = np.asarray(res.history)
    finite = bool(np.all(np.isfinite(hist)))
    row = row_from_times("gain tuning (adam, jacfwd)", train, res.compile_seconds, [res.seconds], work=done,
                         unit="steps/s", group="tune",
                         note=f"{duration:g} s horizon, {per_step:.2f} s/step, loss {hist[0]:.3g} → "
                              f"{np.nanmin(hist):.3g}")  # fmt: skip
    log(fmt_row(row))
    total = res.compile_seconds + res.seconds
    log(f"    whole run: compile {res.compile_seconds:.1f} s + {done} steps {res.seconds:.1f} s = {total:.1f} s")
    return {"env": {**environment(), "dtype": str(sim.mjx_model.opt.timestep.dtype)},
            "rows": [dataclasses.asdict(row)], "steps_done": done, "total_s": total, "loss_history": hist.tolist(),
            "loss_finite": finite, "improved": bool(np.nanmin(hist) <= hist[0])}  # fmt: skip
