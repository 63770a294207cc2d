#!/usr/bin/env bash
# The GPU figures of benchmarks/RESULTS.md: `bash benchmarks/gpu.sh OUTDIR [part ...]`.
# Parts: posture table full (the posture half) and rollout tune energy (the balance half); default all.
# Each benchmark writes OUTDIR/<part>.json (reach-jax bench --save) and OUTDIR/<part>.log, and is cut at
# BENCH_TIMEOUT seconds (default 280) so that one slow part does not lose the others.
set -u
out=${1:?usage: gpu.sh OUTDIR [part ...]}
shift
parts=${*:-posture table full rollout tune energy}
mkdir -p "$out"
bench() {
    local name=$1
    shift
    echo "== $name: reach-jax bench $*"
    timeout "${BENCH_TIMEOUT:-280}" python3 -m reach_jax.cli bench "$@" --device gpu --save "$out/$name.json" \
        >"$out/$name.log" 2>&1
    echo "   exit $? after ${SECONDS}s"
    grep -v -e "^Failed to import" "$out/$name.log" | tail -n 40
}
for p in $parts; do
    case $p in
    posture) bench posture posture --batch 1 1000 100000 1000000 10000000 --optimistix-batch 1 1000 100000 \
        --naive-batch 1 1000 100000 1000000 --brute-batch 100000 --brute-density 16 64 256 --repeat 5 ;;
    table) bench table table --repeat 5 ;;
    full) bench full full --batch 1 1000 100000 1000000 --repeat 3 ;;
    rollout) bench rollout rollout --batch 1024 65536 --duration 0.2 --repeat 3 ;;
    tune) bench tune tune ;;
    energy) bench energy energy --energy-targets 100000 --repeat 3 ;;
    *) echo "unknown part $p" ;;
    esac
done
