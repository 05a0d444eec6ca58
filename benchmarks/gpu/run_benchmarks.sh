#!/usr/bin/env bash
# One GPU command (about 7 min): env throughput, reward cost and training SPS of the MICO lift
# env, each benchmark alone on the GPU (programs compile concurrently, then run one at a time).
#   usage (device tool, carry .whl):  bash benchmarks/gpu/run_benchmarks.sh
# JSON lands in $OUT; copy it to benchmarks/results/ on the CPU machine.
set -u
source benchmarks/gpu/setup.sh || exit 1
OUTDIR=${OUT:-/tmp/out}
mkdir -p "$OUTDIR"
export JAX_COMPILATION_CACHE_DIR=/tmp/jax_cache
quiet() { grep -v "Failed to import .*warp"; }
echo "== env throughput $(date +%T)"
timeout 270 python3 -m benchmarks.bench_env --batches 1024,4096,16384,32768 --steps 20 --repeats 3 \
  --out "$OUTDIR/env_gpu.json" 2>&1 | quiet
echo "== reward cost $(date +%T)"
timeout 60 python3 -m benchmarks.bench_reward --batches 1024,4096,16384,32768 --slots 16 \
  --env-step-json "$OUTDIR/env_gpu.json" --out "$OUTDIR/reward_gpu.json" 2>&1 | quiet
echo "== training SPS $(date +%T)"
timeout 230 python3 -m benchmarks.bench_train --env lift --presets parallel,paper --seeds 1,5 \
  --parallel-envs 2048 --parallel-steps 10 --steps 200 --compare-precision \
  --out "$OUTDIR/train_gpu_lift.json" 2>&1 | quiet
echo "== done $(date +%T)"
ls -la "$OUTDIR"
