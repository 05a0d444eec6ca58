#!/usr/bin/env bash
# CPU-side checks on a GPU host's spare cores beside a GPU study, each pinned to its own 2 cores:
# the LAPACK deadlock check under this host's jax (tests/linalg_deadlock_check.py, both
# lowerings), and the env step with both CPU lowerings (benchmarks.bench_env), then the
# physics-failure study on the GPU. Results land in ${OUT:-.}.
#   bash benchmarks/gpu/run_checks.sh [physics_failures args...]
set -u -o pipefail
source benchmarks/gpu/setup.sh || exit 1
OUT=${OUT:-.}
cpu() { taskset -c "$1" env JAX_PLATFORMS=cpu PGHRL_COMPILE_CACHE=off "${@:2}"; }
for v in xla lapack; do
  cpu 0,1 PGHRL_CPU_LINALG=$v timeout 90 python3 tests/linalg_deadlock_check.py > "$OUT/deadlock_$v.txt" 2>&1
  echo "deadlock check, $v lowering: rc=$? $(tail -1 "$OUT/deadlock_$v.txt")"
done
cpu 2,3 PGHRL_CPU_LINALG=xla timeout 500 python3 -m benchmarks.bench_env --batches 16,128 --steps 10 \
  --no-cpu-mujoco --out "$OUT/env_cpu2_xla.json" > "$OUT/env_cpu2_xla.txt" 2>&1 &
cpu 4,5 PGHRL_CPU_LINALG=lapack timeout 500 python3 -m benchmarks.bench_env --batches 16,128 --steps 10 \
  --no-cpu-mujoco --out "$OUT/env_cpu2_lapack.json" > "$OUT/env_cpu2_lapack.txt" 2>&1 &
taskset -c 6-15 python3 -m experiments.studies.physics_failures --out "$OUT/physics_failures_gpu.json" "$@" 2>&1 \
  | grep -v "Failed to import warp"
wait
tail -n 4 "$OUT"/env_cpu2_*.txt
