#!/usr/bin/env bash
# The sweep's `gpu` preset as one process per task x variant, all training into one folder
# (runs/gpu) on one GPU at once (their compiles overlap on the host's cores), each capped in wall
# time; finished and capped cells and the processes' logs are packed (without checkpoints) into
# $OUT as runs_gpu_<tasks>.tgz.partaa, ...ab (15 MB pieces), for a GPU host whose files are
# copied back rather than shared. Where the results come back:
#   cat runs_gpu_<tasks>.tgz.part* | tar xzf -      # -> runs/gpu (logs in runs/gpu/logs)
#   python -m experiments.sweep --report-only --out runs/gpu
# usage (on the GPU host, with the wheels of download_wheels.sh in .whl/):
#   bash benchmarks/gpu/run_sweep.sh JOBS TRAIN_SECONDS [HARD_TIMEOUT] [extra sweep args...]
#   (whole seconds; give HARD_TIMEOUT whenever extra sweep args follow). TRAIN_SECONDS caps each
#   process's training (compile included; training ends before an epoch that would pass it);
#   HARD_TIMEOUT must also cover start-up, the final checkpoint and the final evaluation (whose
#   compile is slow with many processes): keep it >= TRAIN_SECONDS + 100 with 6 processes. A
#   process the hard limit kills keeps its last checkpoint and resumes from it, but its call's
#   evaluation is lost.
#   JOBS: comma-separated tasks, each trained with every variant in $VARIANTS, or task:v1+v2 for
#   a task with its own variants, e.g. relocate,align,lift:pghrl_squeeze (one process per cell;
#   the GPU's throughput is shared evenly between processes, so mixing jobs in one call loses
#   nothing and saves a call's start-up and compile)
#   e.g. bash benchmarks/gpu/run_sweep.sh lift 330            (then, on the same host)
#        bash benchmarks/gpu/run_sweep.sh relocate,align 330  (fine-tunes runs/gpu/lift)
# Re-running the same command resumes capped cells from their checkpoints (same host only:
# checkpoints stay on it). On another host relocate/align can start from committed lift
# results instead (their policy files: actors only, the critics warm up first), if they were
# trained on the scene mjcf/ holds now (done.json scene_sha256; the sweep refuses others):
#   LIFT_FROM=results/<folder> bash benchmarks/gpu/run_sweep.sh relocate,align 330
# (results/README.md says which folders keep their lift policies).
# CHECK_ONLY=1 (on a CPU machine with the project installed): the same command trains nothing
# and makes the sweep's checks (saved config, scene, lift cells to fine-tune; --check-only) on a
# temporary copy of runs/gpu with LIFT_FROM applied (where the GPU would resume from a
# checkpoint, the check says it starts from the policy file), or CHECK_ONLY=fresh: on an empty
# folder. Exit 2 if a
# check fails:
#   CHECK_ONLY=fresh LIFT_FROM=results/<folder> bash benchmarks/gpu/run_sweep.sh relocate 330 440
# SWEEP_RUNS=runs/<name> trains into that folder instead of runs/gpu (a sweep with other options,
# e.g. relocation and alignment started from their cloned policies:
# relocate,align 440 570 --start-from results/imitate_dagger_lowgrasp_cpu --td3 bc_alpha=2.5).
set -u -o pipefail
JOBS=${1:?JOBS, e.g. lift or relocate,align or relocate,align,lift:pghrl_squeeze}
TRAIN_SECONDS=${2:?TRAIN_SECONDS}
HARD=${3:-$((TRAIN_SECONDS + 230))}
shift 3 2>/dev/null || shift $#
VARIANTS=${VARIANTS:-pghrl,linear,task_only}
SEEDS=${SEEDS:-5}
CELLS=()  # task/variant, one process each
for job in ${JOBS//,/ }; do
  task=${job%%:*}
  case "$task" in lift|relocate|align) ;; *) echo "unknown task '$task' in JOBS=$JOBS"; exit 2 ;; esac
  if [[ "$job" == *:* ]]; then vs=${job#*:}; vs=${vs//+/ }; else vs=${VARIANTS//,/ }; fi
  for v in $vs; do CELLS+=("$task/$v"); done
done
[ ${#CELLS[@]} -gt 0 ] || { echo "JOBS=$JOBS names no cell"; exit 2; }
RUNS=${SWEEP_RUNS:-runs/gpu}  # another folder for a sweep of other options (the folder's config must match)
REAL_RUNS=$RUNS
CHECK_ONLY=${CHECK_ONLY:-}
case "$CHECK_ONLY" in
  ""|1|fresh) ;;
  *) echo "CHECK_ONLY=$CHECK_ONLY: give 1 (a copy of runs/gpu) or fresh (an empty folder, as a fresh machine has)"; exit 2 ;;
esac
if [ -n "$CHECK_ONLY" ]; then
  tmp=$(mktemp -d) || exit 1
  trap 'rm -rf "$tmp"' EXIT  # also on the exits below and on Ctrl-C
  RUNS=$tmp/$(basename "$REAL_RUNS")
  mkdir -p "$RUNS"
  # the contents, not a link: the LIFT_FROM copy below must never touch the real folder
  if [ "$CHECK_ONLY" = 1 ] && [ -d "$REAL_RUNS" ]; then cp -a "$REAL_RUNS"/. "$RUNS"/; fi
else
  source benchmarks/gpu/setup.sh || exit 1
  export JAX_COMPILATION_CACHE_DIR=/tmp/jax_cache
fi
OUTDIR=${OUT:-/tmp/out}
LOGDIR=$RUNS/logs
# sweep_cell TASK VARIANT: SWEEP = the sweep command of one cell, the same for the check and the run
sweep_cell() {
  SWEEP=(python3 -m experiments.sweep --preset gpu --out "$RUNS" --tasks "$1" --variants "$2"
         --seeds "$SEEDS" --max-train-seconds "$TRAIN_SECONDS" --no-render --no-progress --no-report)
}
if [ -n "${LIFT_FROM:-}" ]; then
  # Lift cells that relocate/align start from come from LIFT_FROM; a lift cell of the same variant
  # in this call would retrain the copy.
  for cell in "${CELLS[@]}"; do
    v=${cell#*/}
    case "$cell" in
      lift/*) for c in "${CELLS[@]}"; do
                case "$c" in relocate/"$v"|align/"$v") echo "LIFT_FROM: lift/$v would retrain the copy that $c starts from"; exit 2 ;; esac
              done ;;
      *) if [ ! -f "$RUNS/lift/$v/done.json" ]; then
           for f in done.json policy.msgpack; do
             [ -f "$LIFT_FROM/lift/$v/$f" ] || { echo "LIFT_FROM=$LIFT_FROM has no lift/$v/$f"; exit 2; }
           done
           rm -rf "$RUNS/lift/$v"  # an unfinished lift cell: the committed one replaces it
           # -L: results folders link cells of earlier runs (relative links would break here)
           mkdir -p "$RUNS/lift" && cp -rL "$LIFT_FROM/lift/$v" "$RUNS/lift/$v" && echo "lift/$v from $LIFT_FROM"
         fi ;;
    esac
  done
fi
if [ -n "$CHECK_ONLY" ]; then
  status=0
  for cell in "${CELLS[@]}"; do
    sweep_cell "${cell%/*}" "${cell#*/}"
    said=$("${SWEEP[@]}" --check-only "$@" 2>&1) || status=2
    printf '%s\n' "$said" | grep -v "Failed to import"
  done
  echo "CHECK_ONLY: $([ $status = 0 ] && echo "all ${#CELLS[@]} cell(s) pass and the tree fits" || echo "refused, see the errors above")"
  exit $status
fi
mkdir -p "$OUTDIR" "$LOGDIR"
# GPU memory and utilisation every 20 s while the processes run (how many fit on one card).
# (A shell loop: `nvidia-smi -l -f FILE` buffers and loses everything when it is killed.)
while true; do
  nvidia-smi --query-gpu=timestamp,memory.used,utilization.gpu --format=csv,noheader >> "$LOGDIR/gpu_usage.csv"
  sleep 20
done &
smi=$!
trap 'kill "$smi" 2>/dev/null' EXIT  # the logger never outlives the script
pids=()
for cell in "${CELLS[@]}"; do
  task=${cell%/*}; v=${cell#*/}
  sweep_cell "$task" "$v"
  timeout "$HARD" "${SWEEP[@]}" "$@" > "$LOGDIR/sweep_${task}_$v.log" 2>&1 &
  pids+=($!)
done
for p in "${pids[@]}"; do wait "$p"; echo "process $p exited $?"; done
kill "$smi" 2>/dev/null
echo "GPU memory used at most: $(cut -d, -f2 "$LOGDIR/gpu_usage.csv" | sort -n | tail -n 1)"
# Only this call's cells (lift cells copied from LIFT_FROM or brought back earlier stay out).
parts=("$RUNS/config.json" "$LOGDIR")
for cell in "${CELLS[@]}"; do [ -d "$RUNS/$cell" ] && parts+=("$RUNS/$cell"); done
NAME=$(echo "$JOBS" | tr -c 'A-Za-z0-9\n' '_')
tar czf - --exclude=checkpoints "${parts[@]}" | split -b 15M - "$OUTDIR/runs_gpu_$NAME.tgz.part"
ls -la "$OUTDIR"
for f in "$LOGDIR"/sweep_*.log; do echo "== $f"; grep -v "Failed to import" "$f" | grep -E "^\[|error|Error|done|exited" | tail -n 6; done
