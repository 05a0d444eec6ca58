#!/usr/bin/env bash
# On a GPU host: the env step's cost per solver / contact / timestep setting (benchmarks.bench_env
# --physics, one run, ratios to the first) and the physics-failure study on the same settings
# (experiments.studies.physics_failures: the scripted lift under friction 0.3-2x and mass 0.5-3x;
# its expert solves IK per episode on the host, tens of episodes a second, so keep EPISODES in the
# hundreds). Beside both, on host cores 8-15, the C engine's host side (bench_engine_host, 8
# worker processes against 8 threads). Results land in ${OUT:-.}.
#   bash benchmarks/gpu/run_physics.sh SETTINGS BATCH EPISODES   # e.g. mjcf,ls_4,dt_0.0125 40960 256
set -u -o pipefail
source benchmarks/gpu/setup.sh || exit 1
OUT=${OUT:-.}
taskset -c 8-15 timeout 300 python3 -m benchmarks.bench_engine_host --batches 512,4096 --workers 8 \
  --steps 3 --out "$OUT/engine_host_gpu_host.json" > "$OUT/engine_host.txt" 2>&1 &
taskset -c 0-7 timeout 250 python3 -m benchmarks.bench_env --physics "$1" --batches "$2" --steps 20 \
  --no-cpu-mujoco --out "$OUT/env_gpu_solver.json" 2>&1 | grep --line-buffered -v "import warp"
status=$?
taskset -c 0-7 timeout 290 python3 -m experiments.studies.physics_failures --settings "$1" \
  --episodes "$3" --batch "$3" --friction 0.3,2 --mass 0.5,3 --out "$OUT/physics_failures_gpu.json" \
  2>&1 | grep --line-buffered -v "import warp"
status=$(( status | $? ))
wait
echo "== C engine host side"; grep -v "import warp" "$OUT/engine_host.txt"
exit $status
