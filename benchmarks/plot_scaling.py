"""Plot throughput against batch from saved ``reach-jax bench --save`` files, several devices on one figure.

    python benchmarks/plot_scaling.py OUT.png LABEL=FILE.json [LABEL=FILE.json ...]

e.g. ``python benchmarks/plot_scaling.py docs/bench_scaling.png CPU=cpu_posture.json H100=gpu_posture.json``.
"""

import json
import pathlib
import sys

from reach_jax.plotting import plot_scaling


def main(argv: list[str]) -> int:
    if len(argv) < 2 or any("=" not in a for a in argv[1:]):
        print(__doc__, file=sys.stderr)
        return 2
    runs: dict = {}
    for arg in argv[1:]:
        label, path = arg.split("=", 1)
        runs.setdefault(label, {}).update(json.loads(pathlib.Path(path).read_text())["results"])
    plot_scaling(runs, argv[0], title="reach_jax throughput against batch size: " + ", ".join(runs))
    print(f"wrote {argv[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
