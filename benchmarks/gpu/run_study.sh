#!/usr/bin/env bash
# The `gpu` study (or the part named by the sweep arguments) as one process on a GPU host: each
# task's variants train in one compiled program. The results folder (checkpoints left out,
# policy files kept) and the log are packed into ${OUT:-.}/<name>.tgz.partaa, ...ab (15 MB pieces)
# for a host whose files are copied back rather than shared:
#   cat <name>.tgz.part* | tar xzf -     # -> runs/<name>
# usage (repo root, the wheels of download_wheels.sh in .whl/):
#   bash benchmarks/gpu/run_study.sh TRAIN_SECONDS HARD_TIMEOUT [sweep args...]
#   e.g. bash benchmarks/gpu/run_study.sh 380 580 --tasks lift --env-steps 4000000
# TRAIN_SECONDS caps each task's training (--max-train-seconds); HARD_TIMEOUT the whole process
# (keep room for the compile, the final evaluations and the C-engine check, and keep it under the
# host's own limit for the call: then the results are packed even when the sweep is cut off, and
# the log ends with every thread's stack at the cut, from the sweep's SIGTERM handler).
# Do not pipe this script's output through `tail`: a cut-off call then returns nothing. CHECK_ONLY=1 on a CPU
# machine runs the same sweep with --check-only (nothing trained or written).
set -u -o pipefail
TRAIN=${1:?TRAIN_SECONDS}
HARD=${2:?HARD_TIMEOUT}
shift 2
RUNS=${SWEEP_RUNS:-runs/gpu}
if [ -n "${CHECK_ONLY:-}" ]; then
  exec python -m experiments.sweep --preset gpu --out "$RUNS" --max-train-seconds "$TRAIN" --check-only "$@"
fi
source benchmarks/gpu/setup.sh || exit 1
mkdir -p "$(dirname "$RUNS")"
nvidia-smi --query-gpu=timestamp,utilization.gpu,memory.used --format=csv -l 15 > "$RUNS.gpu_usage.csv" &
SMI=$!
name=$(basename "$RUNS")
# The log also goes straight to ${OUT}: if the host's own limit ends the call before the packing
# below (HARD_TIMEOUT must stay under it), the log of what ran still comes back.
timeout "$HARD" python3 -m experiments.sweep --preset gpu --out "$RUNS" --max-train-seconds "$TRAIN" \
  --no-progress --no-render "$@" 2>&1 | tee "$RUNS.log" "${OUT:-.}/$name.log"
status=${PIPESTATUS[0]}
kill $SMI 2>/dev/null
tar --exclude=checkpoints -czf - "$RUNS" "$RUNS.log" "$RUNS.gpu_usage.csv" | split -b 15m - "${OUT:-.}/$name.tgz.part"
ls -la "${OUT:-.}"
exit "$status"
