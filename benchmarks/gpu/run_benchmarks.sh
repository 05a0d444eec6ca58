#!/usr/bin/env bash
# GPU benchmarks of the MICO lift env, each alone on the GPU (programs compile concurrently on the
# host's cores, then run one at a time). Each part is one <= 10-minute command:
#   bash benchmarks/gpu/run_benchmarks.sh env     # env throughput (1k-32k envs) + reward cost, ~6 min
#   bash benchmarks/gpu/run_benchmarks.sh train   # training SPS: parallel 1 / 5 seeds, TF32 vs fp32, paper
#   bash benchmarks/gpu/run_benchmarks.sh large   # 16k/32k env, parallel training SPS (1, 5 seeds): <= 9 min
#   bash benchmarks/gpu/run_benchmarks.sh train-parallel  # only the second half of `large`: <= 5 min
#   bash benchmarks/gpu/run_benchmarks.sh reward-large    # env 16k/32k + reward cost beside it, one run: <= 6 min
#   bash benchmarks/gpu/run_benchmarks.sh reward-16k      # the same at 16k only, no CPU MuJoCo: <= 4 min
#     (for a short budget: device timeout 250; the tool refused to start a machine with 359 s of
#     budget left in session 12, so call it with more than that)
# (device tool, carry .whl). JSON lands in $OUT; copy it to benchmarks/results/ on the CPU machine.
# Measured on an H200 (2026-12-13): compiling the 8 env-benchmark programs takes ~140 s; one MICO
# training program ~70-110 s (several at once take longer each).
set -u -o pipefail
PART=${1:?which part: env, train, large, train-parallel, reward-large or reward-16k}
case "$PART" in env|train|large|train-parallel|reward-large|reward-16k) ;; *) echo "unknown part $PART (env, train, large, train-parallel, reward-large or reward-16k)"; exit 2 ;; esac
source benchmarks/gpu/setup.sh || exit 1
OUTDIR=${OUT:-/tmp/out}
mkdir -p "$OUTDIR"
export JAX_COMPILATION_CACHE_DIR=/tmp/jax_cache
# bench NAME SECONDS ARGS...: python3 -m benchmarks.NAME ARGS under a time limit, known noise filtered
# out; says how it ended when it failed (the filter never fails the pipeline, so the status is NAME's).
bench() {
  local name=$1 limit=$2; shift 2
  timeout "$limit" python3 -m "benchmarks.$name" "$@" 2>&1 \
    | { grep -v -e "Failed to import .*warp" -e "Delay kernel timed out" || true; } \
    || echo "$name exited ${PIPESTATUS[0]} (124: time limit)"
}
case "$PART" in
  env)
    echo "== env throughput $(date +%T)"
    bench bench_env 420 --batches 1024,4096,16384,32768 --steps 20 --repeats 3 --out "$OUTDIR/env_gpu.json"
    echo "== reward cost $(date +%T)"
    bench bench_reward 90 --batches 1024,4096,16384,32768 --slots 16 \
      $( [ -f "$OUTDIR/env_gpu.json" ] && echo --env-step-json "$OUTDIR/env_gpu.json" ) \
      --out "$OUTDIR/reward_gpu.json" ;;
  train)
    echo "== training SPS $(date +%T)"
    bench bench_train 540 --env lift --presets parallel,paper --seeds 1,5 \
      --parallel-envs 2048 --parallel-steps 10 --steps 200 --compare-precision \
      --out "$OUTDIR/train_gpu_lift.json" ;;
  reward-large)
    # The reward's cost as a fraction of the env step at the large batches, both timed in this
    # run (the README's 16k/32k fraction combines two runs on two machines).
    echo "== env throughput, large batches $(date +%T)"
    bench bench_env "${LARGE_ENV_S:-260}" --batches 16384,32768 --steps 20 --repeats 3 \
      --out "$OUTDIR/env_gpu_large.json"
    echo "== reward cost, large batches $(date +%T)"
    bench bench_reward 90 --batches 16384,32768 --slots 16 \
      $( [ -f "$OUTDIR/env_gpu_large.json" ] && echo --env-step-json "$OUTDIR/env_gpu_large.json" ) \
      --out "$OUTDIR/reward_gpu_large.json" ;;
  reward-16k)
    # reward-large for a short budget: one batch, the GPU rows only (no CPU MuJoCo rollout).
    echo "== env throughput, 16k $(date +%T)"
    bench bench_env 170 --batches 16384 --steps 20 --repeats 3 --no-cpu-mujoco \
      --out "$OUTDIR/env_gpu_16k.json"
    echo "== reward cost, 16k $(date +%T)"
    bench bench_reward 70 --batches 16384 --slots 16 \
      $( [ -f "$OUTDIR/env_gpu_16k.json" ] && echo --env-step-json "$OUTDIR/env_gpu_16k.json" ) \
      --out "$OUTDIR/reward_gpu_16k.json" ;;
  large|train-parallel)
    # One call for what a short device budget leaves: env throughput at the large batches only
    # (1k/4k are in benchmarks/results/env_gpu.json; reward_gpu.json already has the reward cost
    # at 16k/32k, whose fraction of an env step needs these env rows) and MICO training SPS of the
    # parallel preset, 1 and 5 seeds (<= 9 min by the timeouts; both write JSON after every row).
    # `train-parallel` runs the training half alone (the env half is in env_gpu_large.json).
    # (LARGE_ENV_S / LARGE_TRAIN_S shorten the two timeouts when less device time is left.)
    if [ "$PART" = large ]; then
      echo "== env throughput, large batches $(date +%T)"
      bench bench_env "${LARGE_ENV_S:-260}" --batches 16384,32768 --steps 20 --repeats 3 \
        --out "$OUTDIR/env_gpu_large.json"
    fi
    echo "== training SPS $(date +%T)"
    bench bench_train "${LARGE_TRAIN_S:-260}" --env lift --presets parallel --seeds 1,5 \
      --parallel-envs 2048 --parallel-steps 10 --out "$OUTDIR/train_gpu_lift_parallel.json" ;;
esac
echo "== done $(date +%T)"
ls -la "$OUTDIR"
