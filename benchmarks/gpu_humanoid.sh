#!/usr/bin/env bash
# The humanoid figures of benchmarks/RESULTS.md on one GPU: `bash benchmarks/gpu_humanoid.sh OUTDIR`.
# Needs the G1 model (MENAGERIE_ROOT or the [humanoid] extra). 52 box positions × 5 masses = 260 lanes,
# three controllers, then gradient tuning on 8 lanes and the tuned controller on all 260.
set -u
out=${1:?usage: gpu_humanoid.sh OUTDIR}
mkdir -p "$out"
timeout "${BENCH_TIMEOUT:-560}" python3 benchmarks/humanoid_removal.py --positions 52 --masses 1 2 3 4 5 \
    --controllers open-loop pi damping paper --repeat 2 --tune-steps "${TUNE_STEPS:-6}" --tune-lanes 8 \
    --save "$out/humanoid_removal.json" 2>&1 | grep -v -e "^Failed to import"
echo "exit ${PIPESTATUS[0]} after ${SECONDS}s"
