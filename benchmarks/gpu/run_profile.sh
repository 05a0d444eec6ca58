#!/usr/bin/env bash
# On a GPU host: the training profile at 5 and 20 members (bench_train --profile, the gpu sweep's
# shapes) with a short jax.profiler trace, and beside it, on 4 spare host cores, the CPU env step
# with both CPU linear-algebra lowerings (2 cores each). Results land in ${OUT:-.}.
#   bash benchmarks/gpu/run_profile.sh [MEMBERS]     # default 5,20
set -u -o pipefail
source benchmarks/gpu/setup.sh || exit 1
OUT=${OUT:-.}
for v in loop lapack; do
  cores=$([ "$v" = loop ] && echo 0,1 || echo 2,3)
  taskset -c "$cores" env JAX_PLATFORMS=cpu PGHRL_COMPILE_CACHE=off PGHRL_CPU_LINALG=$v timeout 420 \
    python3 -m benchmarks.bench_env --batches 16,128 --steps 10 --no-cpu-mujoco \
    --out "$OUT/env_cpu2_$v.json" > "$OUT/env_cpu2_$v.txt" 2>&1 &
done
taskset -c 4-15 timeout 470 python3 -m benchmarks.bench_train --profile --sweep-preset gpu --members "${1:-5,20}" \
  --trace "$OUT/trace" --trace-epochs 1 --steps 4 --out "$OUT/train_profile_gpu.json"
status=$?
[ -d "$OUT/trace" ] && tar czf "$OUT/trace.tgz" -C "$OUT" trace && rm -rf "$OUT/trace"
wait
for v in loop lapack; do echo "== CPU env step, $v lowering (2 cores)"; tail -n 4 "$OUT/env_cpu2_$v.txt"; done
ls -la "$OUT"
exit $status
