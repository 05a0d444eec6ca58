#!/usr/bin/env bash
# One GPU command (<= 10 min) of the sweep's `gpu` preset: one process per task x variant, all
# training into one folder (runs/gpu) on the one GPU at once (their compiles overlap on the
# host's cores), each capped in wall time; finished and capped cells and the processes' logs are
# packed (without checkpoints) into $OUT as runs_gpu_<tasks>.tgz.partaa, ...ab (15 MB pieces: the
# device tool brings back files of at most 16 MB, 8 files). On the CPU machine:
#   cat runs_gpu_<tasks>.tgz.part* | tar xzf -      # -> runs/gpu (logs in runs/gpu/logs)
#   python -m experiments.sweep --report-only --out runs/gpu
# usage (device tool, carry .whl):
#   bash benchmarks/gpu/run_sweep.sh TASKS TRAIN_SECONDS [HARD_TIMEOUT] [extra sweep args...]
#   (whole seconds; give HARD_TIMEOUT whenever extra sweep args follow)
#   e.g. bash benchmarks/gpu/run_sweep.sh lift 330            (then, on the same warm machine)
#        bash benchmarks/gpu/run_sweep.sh relocate,align 330  (fine-tunes runs/gpu/lift)
# Re-running the same command resumes capped cells from their checkpoints (same machine only:
# checkpoints stay on it). On a fresh machine relocate/align can start from committed lift
# results instead (their policy files: actors only, the critics warm up first), if they were
# trained on the scene mjcf/ holds now (done.json scene_sha256; the sweep refuses others):
#   LIFT_FROM=results/<folder> bash benchmarks/gpu/run_sweep.sh relocate,align 330
set -u -o pipefail
TASKS=${1:?TASKS, e.g. lift or relocate,align}
TRAIN_SECONDS=${2:?TRAIN_SECONDS}
HARD=${3:-$((TRAIN_SECONDS + 230))}
shift 3 2>/dev/null || shift $#
VARIANTS=${VARIANTS:-pghrl,linear,task_only}
SEEDS=${SEEDS:-5}
source benchmarks/gpu/setup.sh || exit 1
export JAX_COMPILATION_CACHE_DIR=/tmp/jax_cache
OUTDIR=${OUT:-/tmp/out}
LOGDIR=runs/gpu/logs
mkdir -p "$OUTDIR" "$LOGDIR"
if [ -n "${LIFT_FROM:-}" ]; then
  case ",$TASKS," in *,lift,*) echo "LIFT_FROM is for relocate/align only (lift would retrain the copies)"; exit 2 ;; esac
  for v in ${VARIANTS//,/ }; do
    if [ ! -f "runs/gpu/lift/$v/done.json" ]; then
      for f in done.json policy.msgpack; do
        [ -f "$LIFT_FROM/lift/$v/$f" ] || { echo "LIFT_FROM=$LIFT_FROM has no lift/$v/$f"; exit 2; }
      done
      rm -rf "runs/gpu/lift/$v"  # an unfinished lift cell: the committed one replaces it
      mkdir -p runs/gpu/lift && cp -r "$LIFT_FROM/lift/$v" "runs/gpu/lift/$v" && echo "lift/$v from $LIFT_FROM"
    fi
  done
fi
# GPU memory and utilisation every 20 s while the processes run (how many fit on one card).
# (A shell loop: `nvidia-smi -l -f FILE` buffers and loses everything when it is killed.)
while true; do
  nvidia-smi --query-gpu=timestamp,memory.used,utilization.gpu --format=csv,noheader >> "$LOGDIR/gpu_usage.csv"
  sleep 20
done &
smi=$!
trap 'kill "$smi" 2>/dev/null' EXIT  # the logger never outlives the script
pids=()
for task in ${TASKS//,/ }; do
  for v in ${VARIANTS//,/ }; do
    timeout "$HARD" python3 -m experiments.sweep --preset gpu --out runs/gpu --tasks "$task" \
      --variants "$v" --seeds "$SEEDS" --max-train-seconds "$TRAIN_SECONDS" --no-render \
      --no-progress --no-report "$@" > "$LOGDIR/sweep_${task}_$v.log" 2>&1 &
    pids+=($!)
  done
done
for p in "${pids[@]}"; do wait "$p"; echo "process $p exited $?"; done
kill "$smi" 2>/dev/null
echo "GPU memory used at most: $(cut -d, -f2 "$LOGDIR/gpu_usage.csv" | sort -n | tail -n 1)"
# Only this call's tasks (lift cells already brought back by an earlier call stay out).
parts=(runs/gpu/config.json "$LOGDIR")
for task in ${TASKS//,/ }; do parts+=("runs/gpu/$task"); done
tar czf - --exclude=checkpoints "${parts[@]}" | split -b 15M - "$OUTDIR/runs_gpu_${TASKS//,/_}.tgz.part"
ls -la "$OUTDIR"
for f in "$LOGDIR"/sweep_*.log; do echo "== $f"; grep -v "Failed to import" "$f" | grep -E "^\[|error|Error|done|exited" | tail -n 6; done
