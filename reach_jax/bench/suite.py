"""``reach-jax bench all``: every benchmark in one run and the checks on its figures.

:data:`QUICK` holds the CI sizes of each benchmark (``--quick``): small
batches, short horizons, one repeat. Those figures are not meant to be quoted;
they prove that every figure is produced, finite, and that reach_jax and each
peer agree on the answers they were timed on (:func:`check`).
"""

from __future__ import annotations

import math

from reach_jax.errors import ReachJaxError

BENCHMARKS = ("posture", "full", "table", "rollout", "tune", "energy")
"""What ``bench all`` runs; ``view`` (the viewer's drag latency) is apart: it needs the ``[viewer]`` extra."""

QUICK_TABLE = dict(distances=(0.30, 0.45, 0.60, 0.70), angles=(-0.5236, 0.0, 0.5236))
"""A 108-cell reach table (4 distances × 3³ orientations) for the quick runs."""


class BenchCheckError(ReachJaxError):
    """A benchmark figure is missing or not finite, or reach_jax and a peer disagree."""


def run(what: str, quick: bool = False, dtype: str = "float32", repeat: int | None = None, batches=None,
        log=print, **kw) -> dict:  # fmt: skip
    """One benchmark by name with the CLI's defaults (or :data:`QUICK` sizes); ``kw`` overrides them."""
    from reach_jax.bench import energy, posture, rollout, table, tune

    if what == "view":
        try:
            import viser  # noqa: F401
        except ImportError:
            raise ReachJaxError("bench view needs viser: pip install -e '.[viewer]'") from None
        from reach_jax.bench import view

        return view.bench_view(drags=10 if quick else 50, log=log, **kw)

    rep = repeat if repeat is not None else (1 if quick else None)
    if what == "posture":
        plan = posture.PeerPlan.quick() if quick else posture.PeerPlan()
        args = dict(batches=batches or ((1, 1_000) if quick else (1, 1_000, 100_000, 1_000_000)), dtype=dtype,
                    repeat=rep or 5, plan=kw.pop("plan", plan), quick_floor=quick)  # fmt: skip
        return posture.bench_posture(**args, **kw, log=log)
    if what == "full":
        tab = kw.pop("table", None)
        if tab is None and quick:
            tab = _quick_table()
        return posture.bench_full(batches=batches or ((16,) if quick else (1, 1_000)), dtype=dtype, repeat=rep or 5,
                                  table=tab, quick_floor=quick, log=log, **kw)  # fmt: skip
    if what == "table":
        args = dict(QUICK_TABLE) if quick else {}
        return table.bench_table(repeat=rep or 3, log=log, **args, **kw)
    if what == "rollout":
        b = batches or ((4,) if quick else (1, 256, 4096))
        dur = kw.pop("duration", 0.1 if quick else 0.5)
        return rollout.bench_rollout(b, duration=dur, repeat=rep or 3, c_steps=2_000 if quick else 20_000, log=log,
                                     **kw)  # fmt: skip
    if what == "tune":
        args = dict(train=2, duration=0.1, steps=2) if quick else {}
        args.update(kw)
        return tune.bench_tune(log=log, **args)
    if what == "energy":
        args = dict(n=16, payloads=(5.0,), grad_batch=8, grad_objectives=("displacement",)) if quick else {}
        args.update(kw)
        return energy.bench_energy(dtype=dtype, repeat=rep or 3, log=log, **args)
    raise ReachJaxError(f"unknown benchmark {what!r}; one of {', '.join(BENCHMARKS)}, 'view' or 'all'")


def _quick_table():
    from reach_jax.robot import drc_hubo
    from reach_jax.table import build_table

    return build_table(drc_hubo(), "right", progress=False, **QUICK_TABLE)


def bench_all(quick: bool = False, dtype: str = "float32", repeat: int | None = None, only=BENCHMARKS,
              log=print) -> dict:  # fmt: skip
    """Every benchmark in ``only``, in order; {"env", "results": {name: result}}."""
    from reach_jax.bench.timing import environment

    results = {}
    for what in only:
        log(f"== bench {what}{' (quick)' if quick else ''}")
        results[what] = run(what, quick=quick, dtype=dtype, repeat=repeat, log=log)
    return {"env": environment(), "quick": quick, "results": results}


def _finite(x) -> bool:
    return x is not None and isinstance(x, (int, float)) and math.isfinite(x)


def check(what: str, res: dict) -> list[str]:
    """Problems with one benchmark's result (empty if none): missing or non-finite figures, disagreement."""
    bad = []
    rows = res.get("rows", [])
    if not rows:
        bad.append(f"{what}: no figures")
    for r in rows:
        for key in ("median_s", "per_s"):
            if not (_finite(r[key]) and r[key] > 0):
                bad.append(f"{what}: {r['name']}@{r['batch']}: {key} = {r[key]!r}")
        if r["compile_s"] is not None and not (_finite(r["compile_s"]) and r["compile_s"] >= 0):
            bad.append(f"{what}: {r['name']}@{r['batch']}: compile_s = {r['compile_s']!r}")
    for k, v in res.get("ratios", {}).items():
        if not (_finite(v) and v > 0):
            bad.append(f"{what}: ratio {k} = {v!r}")
    if what == "posture":
        for peer, a in res["agreement"].items():
            if peer.startswith("brute force"):
                continue  # agreement within the grid spacing is checked by the tests of peers.brute_force
            if a["both_ok"] == 0 or a["same_minimum"] < 0.75 * a["both_ok"]:
                bad.append(f"posture: {peer}: only {a['same_minimum']}/{a['both_ok']} lanes at reach_jax's minimum")
            elif a["max_abs_dtheta"] is not None and a["max_abs_dtheta"] > 1e-3:
                bad.append(f"posture: {peer}: max |Δθ| {a['max_abs_dtheta']:.2e} at the same minimum")
    if what in ("posture", "full"):
        fl = res.get("floor")
        if fl is not None and "error" in fl:
            bad.append(f"{what}: floor: {fl['error']}")
        elif fl is not None and not (_finite(fl["measured_over_floor"]) and fl["measured_over_floor"] >= 1.0):
            bad.append(f"{what}: measured/floor = {fl['measured_over_floor']!r} (must be ≥ 1)")
    if what == "view" and not res.get("valid", 0) >= 0.9:  # a failed drag draws fast: its latency means nothing
        bad.append(f"view: only {res.get('valid', 0):.0%} of the drags got a valid posture")
    if what == "rollout":
        a = res["agreement"]
        if not (_finite(a["max_abs_dzmp_m"]) and a["max_abs_dzmp_m"] < 1e-3):
            bad.append(f"rollout: MJX and C MuJoCo ZMP differ by {a['max_abs_dzmp_m']!r} m")
    if what == "table" and not (res["mm_finite"] and 0 < res["reachable_fraction"] <= 1):
        bad.append(f"table: reachable fraction {res['reachable_fraction']!r}, finite {res['mm_finite']}")
    if what == "tune" and not (res["loss_finite"] and res["improved"]):
        bad.append(f"tune: loss history {res['loss_history']!r}")
    if what == "energy":
        for s in res["savings"]:
            # A local method: the energy LM may end at a worse local minimum on a rare lane (0.05–0.07 % of 1e5
            # lanes on an H100), but never on more than a few in a thousand.
            if not (s["saved_J_median"] > 0 and s["lanes_energy_higher"] <= 0.005 * s["lanes_valid_both"]):
                bad.append(f"energy: {s['payload_kg']} kg: saved {s['saved_J_median']!r} J, "
                           f"{s['lanes_energy_higher']} of {s['lanes_valid_both']} lanes higher")  # fmt: skip
        for r in rows:
            if "NOT" in r["note"]:
                bad.append(f"energy: {r['name']}: {r['note']}")
    return bad


def check_all(res: dict) -> list[str]:
    out = []
    for what, r in res["results"].items():
        out += check(what, r)
    return out
