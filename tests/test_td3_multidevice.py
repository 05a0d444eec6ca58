"""Data-parallel TD3 on 4 virtual CPU devices, in a subprocess (the device-count flag must be
set before jax is imported, which pytest's process has already done)."""

import os
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(REPO, "tests", "multidevice_td3_check.py")


@pytest.mark.slow  # 51 s of a cold 2-core suite (its own process compiles everything again)
def test_four_devices_match_one_and_resume_exactly():
    env = dict(os.environ, PYTHONPATH=REPO, JAX_PLATFORMS="cpu")
    env.pop("XLA_FLAGS", None)
    proc = subprocess.run(
        [sys.executable, SCRIPT], env=env, capture_output=True, text=True, timeout=300
    )
    print(proc.stdout[-2000:])
    assert proc.returncode == 0 and proc.stdout.strip().endswith("OK"), (
        proc.stdout[-3000:] + proc.stderr[-5000:]
    )
