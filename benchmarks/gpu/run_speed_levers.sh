#!/usr/bin/env bash
# On a GPU host: what each speed lever buys, in one run on one card: the env step per physics
# setting at BATCH envs (bench_env --physics, ratios to the first setting), then the training
# profile at MEMBERS members with float32 and with bfloat16 networks (bench_train --profile, the
# gpu sweep's shapes). Each part has its own time limit, so a slow one leaves the others' JSON.
#   bash benchmarks/gpu/run_speed_levers.sh SETTINGS BATCH MEMBERS
#   e.g. bash benchmarks/gpu/run_speed_levers.sh mjcf,ls_4,iterations_6,dt_0.0125,fast,newton_16 40960 20
set -u -o pipefail
source benchmarks/gpu/setup.sh || exit 1
OUT=${OUT:-.}
timeout 250 python3 -m benchmarks.bench_env --physics "$1" --batches "$2" --steps 20 --no-cpu-mujoco \
  --out "$OUT/env_gpu_levers.json" 2>&1 | grep --line-buffered -v "import warp"
status=$?
for dtype in float32 bfloat16; do
  timeout 160 python3 -m benchmarks.bench_train --profile --sweep-preset gpu --members "$3" \
    --td3 network_dtype=$dtype --out "$OUT/train_profile_$dtype.json" 2>&1 | grep --line-buffered -v "import warp"
  status=$(( status | $? ))
done
ls -la "$OUT"
exit $status
