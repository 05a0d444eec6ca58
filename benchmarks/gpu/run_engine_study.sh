#!/usr/bin/env bash
# Where MJX and MuJoCo's C engine agree, on a GPU host: one `experiments.studies.engine_agreement` process
# per physics setting, all at once (MJX on the GPU, the C engine on THREADS cores each), then the
# env's cost under each setting, measured in one run (`benchmarks.bench_env --physics`).
# JSON lands in ${OUT:-/tmp/out}: engine_agreement_gpu_<setting>.json, env_gpu_physics.json.
#   bash benchmarks/gpu/run_engine_study.sh capsules,mjcf,spheres_3
# (repo root, the wheels of download_wheels.sh in .whl/).
set -u -o pipefail
SETTINGS=${1:?comma-separated settings of experiments.studies.engine_agreement.SETTINGS}
THREADS=${THREADS:-4}
POLICY=${POLICY:-results/2026-12-25-study-gpu/lift/pghrl/policy.msgpack}
source benchmarks/gpu/setup.sh || exit 1
OUTDIR=${OUT:-/tmp/out}
mkdir -p "$OUTDIR"
export JAX_COMPILATION_CACHE_DIR=/tmp/jax_cache
for s in ${SETTINGS//,/ }; do
  timeout "${STUDY_S:-420}" python3 -m experiments.studies.engine_agreement --tasks "${TASKS:-lift,relocate,align}" \
    --episodes 64 --settings "$s" --hold-episodes 16 --policy "$POLICY" --policy-episodes 32 \
    --threads "$THREADS" --speed-steps 0 --out "$OUTDIR/engine_agreement_gpu_$s.json" \
    > "$OUTDIR/engine_agreement_$s.log" 2>&1 &
done
wait
tail -n 40 "$OUTDIR"/engine_agreement_*.log
timeout "${ENV_S:-150}" python3 -m benchmarks.bench_env --batches "${BATCHES:-4096}" --steps 20 --repeats 3 \
  --physics "$SETTINGS" --no-cpu-mujoco --out "$OUTDIR/env_gpu_physics.json" 2>&1 | grep -v warp
