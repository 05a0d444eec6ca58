#!/usr/bin/env bash
# On a GPU host: what each speed lever buys, in one run on one card: the env step per physics
# setting at BATCH envs (bench_env --physics, ratios to the first setting), then the training
# profile at MEMBERS members with float32 and with bfloat16 networks (bench_train --profile, the
# gpu sweep's shapes). Each part has its own time limit, so a slow one leaves the others' JSON.
#   bash benchmarks/gpu/run_speed_levers.sh SETTINGS BATCH MEMBERS [FIELD=VALUE ...]
#   e.g. bash benchmarks/gpu/run_speed_levers.sh mjcf,fast,spheres_2 40960 20
# FIELD=VALUE: EnvConfig overrides of the bfloat16 profile only (e.g. max_contacts=null: the full
# solver, where the gpu preset caps the contacts at 20), so its
# ratio to the float32 one is what the levers buy together.
set -u -o pipefail
source benchmarks/gpu/setup.sh || exit 1
OUT=${OUT:-.}
# About 80 s a setting at 40,960 envs on an H100 (compile 45-60 s, then the timing): the physics
# part's limit grows with the settings; with the two 160 s profiles, more than 3 settings pass a
# 600 s call (run bench_env alone for more: its JSON is written after every setting).
n=$(echo "$1" | tr ',' '\n' | grep -c .)
limit=$((85 * n + 20))
if [ $((limit + 320)) -gt 580 ]; then
  echo "note: $n settings take up to ${limit} s, the profiles 320 s more: a 600 s call may cut them"
fi
timeout "$limit" python3 -m benchmarks.bench_env --physics "$1" --batches "$2" --steps 20 --repeats 2 \
  --no-cpu-mujoco --out "$OUT/env_gpu_levers.json" 2>&1 | grep --line-buffered -v "import warp"
status=$?
members=$3
shift 3
env_args=()
for kv in "$@"; do env_args+=(--env "$kv"); done
for dtype in float32 bfloat16; do
  extra=()
  [ "$dtype" = bfloat16 ] && extra=("${env_args[@]}")
  timeout 160 python3 -m benchmarks.bench_train --profile --sweep-preset gpu --members "$members" \
    --td3 network_dtype=$dtype "${extra[@]}" --out "$OUT/train_profile_$dtype.json" 2>&1 \
    | grep --line-buffered -v "import warp"
  status=$(( status | $? ))
done
ls -la "$OUT"
exit $status
