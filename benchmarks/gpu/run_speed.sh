#!/usr/bin/env bash
# On a GPU host, the step's speed levers in one call. (1) Physics: per solver / contact / timestep
# setting, the scripted lift under hand-cube friction 0.3-2x and cube mass 0.5-3x (invalid and
# success rates) and the env step's time on held grasps (experiments.studies.physics_failures, ratios
# to the first setting). (2) With MEMBERS, the training step's per-phase profile at MEMBERS members
# with the gpu sweep's shapes (bench_train --profile). Beside both, on host cores 8-15, the C engine's host side
# (bench_engine_host, 8 worker processes against 8 threads). Results land in ${OUT:-.}.
#   bash benchmarks/gpu/run_speed.sh SETTINGS EPISODES [MEMBERS]
#   e.g. bash benchmarks/gpu/run_speed.sh mjcf,ls_4,spheres_2,dt_0.0125 4096 20   (about 480 s)
set -u -o pipefail
source benchmarks/gpu/setup.sh || exit 1
OUT=${OUT:-.}
taskset -c 8-15 timeout 250 python3 -m benchmarks.bench_engine_host --batches 512,4096 --workers 8 \
  --steps 3 --out "$OUT/engine_host_gpu_host.json" > "$OUT/engine_host.txt" 2>&1 &
taskset -c 0-7 timeout 250 python3 -m experiments.studies.physics_failures --settings "$1" \
  --episodes "$2" --batch "$2" --friction 0.3,2 --mass 0.5,3 --out "$OUT/physics_speed_gpu.json" 2>&1 \
  | grep --line-buffered -v "import warp"
status=$?
if [ -n "${3:-}" ]; then
  taskset -c 0-7 timeout 210 python3 -m benchmarks.bench_train --profile --sweep-preset gpu \
    --members "$3" --out "$OUT/train_profile_gpu.json" 2>&1 | grep --line-buffered -v "import warp"
  status=$(( status | $? ))
fi
wait
echo "== C engine host side"; cat "$OUT/engine_host.txt"
ls -la "$OUT"
exit $status
