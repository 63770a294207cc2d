"""Posture-selection benchmark (the script behind ``reach-jax bench posture``).

    python benchmarks/bench_posture.py [--batch 1 1000 100000 1000000] [--dtype float32] [--output json]

Arguments are those of ``reach-jax bench posture``; figures and how they were
taken are in benchmarks/RESULTS.md.
"""

import sys

from reach_jax.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "posture", *sys.argv[1:]]))
