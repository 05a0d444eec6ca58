#!/usr/bin/env bash
# On a GPU host: the env step's cost per solver setting (benchmarks.bench_env --physics, one
# run, ratios to the first) and the physics-failure study (experiments.studies.physics_failures) on the
# same settings. Results land in ${OUT:-.}.
#   bash benchmarks/gpu/run_physics.sh SETTINGS BATCH EPISODES   # e.g. mjcf,iterations_8 10240 256
set -u -o pipefail
source benchmarks/gpu/setup.sh || exit 1
OUT=${OUT:-.}
timeout 250 python3 -m benchmarks.bench_env --physics "$1" --batches "$2" --steps 20 --no-cpu-mujoco \
  --out "$OUT/env_gpu_solver.json" 2>&1 | grep --line-buffered -v "import warp"
timeout 290 python3 -m experiments.studies.physics_failures --settings "$1" --episodes "$3" --batch "$3" \
  --friction 0.3,2 --mass 0.5,3 --out "$OUT/physics_failures_gpu.json" 2>&1 | grep --line-buffered -v "import warp"
