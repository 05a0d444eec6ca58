#!/usr/bin/env bash
# One GPU command (<= 10 min): the `gpu` preset on lift, the reward variants trained in parallel
# processes on the one GPU (their compiles overlap on the host's 16 cores), each capped in wall
# time; results (without the large checkpoints) are packed into $OUT.
#   usage (device tool, carry .whl):  bash benchmarks/gpu/run_lift_sweep.sh SEEDS TRAIN_SECONDS
set -u
SEEDS=${1:-5}
TRAIN_SECONDS=${2:-330}
HARD=${3:-$((TRAIN_SECONDS + 200))}
source benchmarks/gpu/setup.sh || exit 1
export JAX_COMPILATION_CACHE_DIR=/tmp/jax_cache
OUTDIR=${OUT:-/tmp/out}
mkdir -p "$OUTDIR" runs
pids=()
for v in pghrl linear task_only; do
  timeout "$HARD" python3 -m experiments.sweep --preset gpu --tasks lift --variants "$v" \
    --seeds "$SEEDS" --out "runs/gpu_$v" --max-train-seconds "$TRAIN_SECONDS" --env-steps 50000000 \
    --no-render --no-progress > "$OUTDIR/sweep_$v.log" 2>&1 &
  pids+=($!)
done
for p in "${pids[@]}"; do wait "$p"; echo "process $p exited $?"; done
nvidia-smi --query-gpu=name,memory.used,memory.total --format=csv,noheader
tar czf "$OUTDIR/runs_gpu_lift.tgz" --exclude=checkpoints runs
ls -la "$OUTDIR"
tail -n 5 "$OUTDIR"/sweep_*.log
