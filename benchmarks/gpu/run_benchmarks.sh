#!/usr/bin/env bash
# GPU benchmarks of the MICO lift env, each alone on the GPU (programs compile concurrently on the
# host's cores, then run one at a time). Each part takes at most 10 minutes:
#   bash benchmarks/gpu/run_benchmarks.sh env     # env throughput (1k-32k envs) + reward cost, ~6 min
#   bash benchmarks/gpu/run_benchmarks.sh train   # training SPS: parallel 1 / 5 seeds, TF32 vs fp32, paper
#   bash benchmarks/gpu/run_benchmarks.sh large   # 16k/32k env, parallel training SPS (1, 5 seeds): <= 9 min
#   bash benchmarks/gpu/run_benchmarks.sh train-parallel  # only the second half of `large`: <= 5 min
#   bash benchmarks/gpu/run_benchmarks.sh reward-large    # env 16k/32k + reward cost beside it, one run: <= 6 min
#   bash benchmarks/gpu/run_benchmarks.sh reward-16k      # the same at 16k only, no CPU MuJoCo: <= 4 min
# (on the GPU host, with the wheels of download_wheels.sh in .whl/). JSON lands in $OUT; copy it
# to benchmarks/results/.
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
# env_then_reward LABEL BATCHES ENV_S REWARD_S NAME [bench_env args...]: env throughput at BATCHES
# (env_gpu$NAME.json), then the reward's cost at the same batches beside those env steps
# (reward_gpu$NAME.json; alone if the env benchmark wrote nothing), under the two time limits.
env_then_reward() {
  local label=$1 batches=$2 env_s=$3 reward_s=$4 name=$5; shift 5
  echo "== env throughput$label $(date +%T)"
  bench bench_env "$env_s" --batches "$batches" --steps 20 --repeats 3 "$@" \
    --out "$OUTDIR/env_gpu$name.json"
  echo "== reward cost$label $(date +%T)"
  bench bench_reward "$reward_s" --batches "$batches" --slots 16 \
    $( [ -f "$OUTDIR/env_gpu$name.json" ] && echo --env-step-json "$OUTDIR/env_gpu$name.json" ) \
    --out "$OUTDIR/reward_gpu$name.json"
}
case "$PART" in
  env)
    env_then_reward "" 1024,4096,16384,32768 420 90 "" ;;
  train)
    echo "== training SPS $(date +%T)"
    bench bench_train 540 --env lift --presets parallel,paper --seeds 1,5 \
      --parallel-envs 2048 --parallel-steps 10 --steps 200 --compare-precision \
      --out "$OUTDIR/train_gpu_lift.json" ;;
  reward-large)
    # The reward's cost as a fraction of the env step at the large batches, both timed in this
    # run (the 2026-12-13/16 H200 fraction at 16k/32k combined two runs on two machines).
    env_then_reward ", large batches" 16384,32768 "${LARGE_ENV_S:-260}" 90 _large ;;
  reward-16k)
    # reward-large for a short budget: one batch, the GPU rows only (no CPU MuJoCo rollout).
    env_then_reward ", 16k" 16384 170 70 _16k --no-cpu-mujoco ;;
  large|train-parallel)
    # A short run: env throughput at the large batches only
    # (1k/4k are in benchmarks/results/env_gpu.json; reward_gpu.json already has the reward cost
    # at 16k/32k, whose fraction of an env step needs these env rows) and MICO training SPS of the
    # parallel preset, 1 and 5 seeds (<= 9 min by the timeouts; both write JSON after every row).
    # `train-parallel` runs the training half alone (the env half is in env_gpu_large.json).
    # (LARGE_ENV_S / LARGE_TRAIN_S shorten the two timeouts.)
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
