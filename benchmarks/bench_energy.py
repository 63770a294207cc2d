"""Energy-objective benchmark (the script behind ``reach-jax bench energy``).

    python benchmarks/bench_energy.py [--energy-targets 1000] [--plot docs/energy_vs_displacement.png] [--output json]

Arguments are those of ``reach-jax bench``; figures and how they were taken are
in benchmarks/RESULTS.md.
"""

import sys

from reach_jax.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", "energy", *sys.argv[1:]]))
