#!/usr/bin/env bash
# On a CPU machine with internet: fetch the Python 3.12 wheels the GPU machine lacks into .whl/
# (ignored by git, carried to the device with `carry: [".whl"]`). The GPU image already has
# jax 0.11.2 (CUDA), flax, optax, orbax-checkpoint, chex, etils, numpy, scipy.
# mujoco-studio and pyopengl are left out although mujoco's metadata names them: setup.sh installs
# with --no-deps and MUJOCO_GL=disable, and `import mujoco` / mujoco.rollout / mjx work without
# them (checked with mujoco 4.0.1), and are 12 MB that an offline install need not carry.
# tensorboardX writes the training runs' event files; protobuf is its one compiled dependency,
# pinned to the pair that runs beside orbax-checkpoint on the CPU machines (0.4 MB together).
set -euo pipefail
cd "$(dirname "$0")/../.."
grep -qx "/.whl/" .git/info/exclude 2>/dev/null || echo "/.whl/" >> .git/info/exclude
mkdir -p .whl
PLAT=(--platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64
      --platform manylinux2014_x86_64 --platform manylinux_2_34_x86_64 --platform manylinux_2_35_x86_64
      --platform manylinux_2_31_x86_64 --platform manylinux_2_24_x86_64)
for pkg in mujoco==4.0.1 mujoco-core==4.0.1 mujoco-mjx==3.17.0 glfw trimesh tqdm absl-py \
           tensorboardX==2.6.5 protobuf==7.37.1; do
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp "${PLAT[@]}" -d .whl "$pkg"
done
# BRAX=1: also Brax and what its trainers import (flask and the viewer's packages are not needed
# to train: checked by importing brax.training.agents.ppo/sac with them blocked; PyYAML is in the
# GPU image). 0.6 MB together, beside the 12.2 MB above.
if [ -n "${BRAX:-}" ]; then
  for pkg in brax==0.14.2 jaxopt==0.8.5 ml_collections==1.1.0; do
    python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp "${PLAT[@]}" -d .whl "$pkg"
  done
fi
# mujoco-mjx's wheel is mostly its own tests' data (6.5 of 7.3 MB): repacked without it.
python3 - <<'PY'
import glob, zipfile
for path in glob.glob(".whl/mujoco_mjx-*.whl"):
    src = zipfile.ZipFile(path)
    names = [n for n in src.namelist() if "/mjx/test_data/" not in n]
    if len(names) == len(src.namelist()):
        continue
    items = [(src.getinfo(n), src.read(n)) for n in names]
    src.close()
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as out:
        for info, data in items:
            if info.filename.endswith(".dist-info/RECORD"):
                data = b"".join(l for l in data.splitlines(True) if b"/mjx/test_data/" not in l)
            out.writestr(info, data)
PY
ls -la .whl
