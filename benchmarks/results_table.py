"""Markdown tables from saved ``reach-jax bench --save`` files (how RESULTS.md's tables are made).

python benchmarks/results_table.py FILE.json [FILE.json ...]
"""

import json
import pathlib
import sys


def _s(x: float) -> str:
    if x >= 1:
        return f"{x:.3g} s" if x < 100 else f"{x:.0f} s"
    return f"{x * 1e3:.3g} ms" if x >= 1e-3 else f"{x * 1e6:.3g} µs"


def table(results: dict) -> str:
    out = [
        "| what | batch | compile | run (median [min–max]) | throughput | note |",
        "| --- | ---: | ---: | ---: | ---: | --- |",
    ]
    for res in results.values():
        for r in res["rows"]:
            comp = "—" if r["compile_s"] is None else f"{r['compile_s']:.2f} s"
            run = _s(r["median_s"]) + (f" [{_s(r['min_s'])}–{_s(r['max_s'])}]" if r["max_s"] > r["min_s"] else "")
            name = f"{r['name']} (peer)" if r["peer"] else f"**{r['name']}**"
            out.append(f"| {name} | {r['batch']:,} | {comp} | {run} | {r['per_s']:.3g} {r['unit']} | {r['note']} |")
    return "\n".join(out)


def main(paths: list[str]) -> int:
    for p in paths:
        d = json.loads(pathlib.Path(p).read_text())
        if not d.get("results"):  # another script's raw figures (humanoid_removal.py, balance --monte-carlo)
            print(f"<!-- {p}: not a `reach-jax bench --save` file, skipped -->\n")
            continue
        env = next(iter(d["results"].values()))["env"]
        print(f"<!-- {p}: {env['device']}, jax {env['jax']}, mujoco {env.get('mujoco')}, {env['date']} -->")
        print(table(d["results"]))
        for what, res in d["results"].items():
            for k, v in (res.get("ratios") or {}).items():
                print(f"- ratio {k}: {v:,.3g}×")
            fl = res.get("floor")
            if fl and "error" not in fl:
                print(f"- floor ({what}): {fl['flops_per_lane']:.4g} flop + {fl['transcendentals_per_lane']:.3g} "
                      f"transcendental /lane, {fl['bytes_per_lane']:.3g} B/lane; floor {_s(fl['floor_s'])} "
                      f"({fl['bound']}); measured {fl['measured_over_floor']:.3g}× the floor")  # fmt: skip
        if d.get("problems"):
            print("- problems: " + "; ".join(d["problems"]))
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
