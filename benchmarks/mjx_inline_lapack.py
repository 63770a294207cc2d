"""What ``reach_jax._util.mjx.jit``'s inline factorisations cost: the G1 removal rollout compiled with it and with a
plain ``jax.jit`` (jaxlib's LAPACK ``potrf``/``trsm``), at a batch small enough for LAPACK not to hang.

    python benchmarks/mjx_inline_lapack.py --lanes 8 --save benchmarks/results/x.json

Compile (``lower().compile()``) and run are timed apart (``bench.timing.time_compiled``: one warm-up call,
then ``--repeat`` runs, ``block_until_ready`` before each clock read); both
programs run the same inputs, and their outcomes are compared lane by lane. Above about 32 lanes on a
2-core CPU the LAPACK program hangs (benchmarks/RESULTS.md), so do not raise ``--lanes`` there.
"""

from __future__ import annotations

import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np


def main(argv=None) -> dict:
    p = argparse.ArgumentParser()
    p.add_argument("--lanes", type=int, default=8)
    p.add_argument("--repeat", type=int, default=2)
    p.add_argument("--save")
    args = p.parse_args(argv)

    from reach_jax import humanoid
    from reach_jax._util import mjx as _mjx
    from reach_jax.bench.timing import environment, time_compiled
    from reach_jax.humanoid import removal
    from reach_jax.humanoid import sequence as hseq
    from reach_jax.humanoid import sim as hsim

    n = args.lanes
    sim = hsim.make_sim(humanoid.g1())
    at = np.stack([np.linspace(0.27, 0.33, n), np.linspace(-0.18, -0.11, n)], 1)
    masses = np.linspace(1.0, 5.0, n)
    keys, ff, xy = removal.prepare(sim, at, masses)
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    inputs = (hsim.mjx_model(sim), removal.named_controller(sim, "paper"), f32(keys.qpos), ff, f32(xy), f32(masses))
    lanes = jax.vmap(lambda mx, c, k, f, q, m: hseq.rollout_one(sim, mx, c, k, f, q, m), (None, None, 0, 0, 0, 0))
    out = {"lanes": n, "steps_per_lane": sim.n_steps, "environment": environment(), "programs": {}}
    results = {}
    for name, jit in (("inline (_mjx.jit)", _mjx.jit), ("lapack (jax.jit)", jax.jit)):
        t_compile, runs, trace = time_compiled(jit(lanes), inputs, args.repeat)
        res = results[name] = removal.summarize(sim, at, jax.tree.map(np.asarray, trace), keys)
        out["programs"][name] = {
            "compile_s": t_compile,
            "run_s": runs,
            "steps_per_s": n * sim.n_steps / min(runs),
            "success": res.success.tolist(),
        }
        print(name, json.dumps(out["programs"][name]), flush=True)
    a, b = results.values()
    out["same_success"] = bool(np.array_equal(a.success, b.success))
    out["max_margin_difference_m"] = float(np.nanmax(np.abs(a.peak_zmp_margin - b.peak_zmp_margin)))
    print(json.dumps({k: out[k] for k in ("same_success", "max_margin_difference_m")}))
    if args.save:
        with open(args.save, "w") as f:
            json.dump(out, f, indent=2, default=str)
    return out


if __name__ == "__main__":
    main()
