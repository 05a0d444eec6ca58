"""pghrl_jax.cpu_codegen: XLA's CPU backend at LLVM level 2 on CPU-only machines, never over a
level the user chose and never where an accelerator plugin is installed."""

import os
import subprocess
import sys

import pytest

import pghrl_jax
from pghrl_jax import cpu_codegen


def test_this_cpu_process_runs_at_level_2():
    assert pghrl_jax.CPU_OPT_LEVEL == "2"
    assert "--xla_backend_optimization_level=2" in os.environ["XLA_FLAGS"].split()


@pytest.mark.parametrize(
    "env, plugins, level, flags",
    [
        ({"JAX_PLATFORMS": "cpu"}, True, "2", "--xla_backend_optimization_level=2"),
        ({}, False, "2", "--xla_backend_optimization_level=2"),
        ({}, True, None, ""),  # a GPU plugin is installed: its compiler keeps XLA's level
        ({"JAX_PLATFORMS": "cuda"}, False, None, ""),
        ({"PGHRL_CPU_OPT_LEVEL": "default", "JAX_PLATFORMS": "cpu"}, False, None, ""),
        (
            {"XLA_FLAGS": "--xla_backend_optimization_level=3", "JAX_PLATFORMS": "cpu"},
            False,
            "3",
            "--xla_backend_optimization_level=3",
        ),
        (
            {"XLA_FLAGS": "--xla_cpu_use_thunk_runtime=true", "JAX_PLATFORMS": "cpu"},
            False,
            "2",
            "--xla_cpu_use_thunk_runtime=true --xla_backend_optimization_level=2",
        ),
    ],
)
def test_level_is_set_only_on_cpu_only_machines(monkeypatch, env, plugins, level, flags):
    for name in ("JAX_PLATFORMS", "XLA_FLAGS", cpu_codegen.ENV_VAR):
        monkeypatch.delenv(name, raising=False)
    for name, value in env.items():
        monkeypatch.setenv(name, value)
    found = ["xla_cuda12"] if plugins else []
    monkeypatch.setattr(cpu_codegen.importlib.metadata, "entry_points", lambda group: found)
    monkeypatch.setattr(cpu_codegen.importlib.util, "find_spec", lambda name: None)
    assert cpu_codegen.use_level_2_on_cpu() == level
    assert os.environ.get("XLA_FLAGS", "") == flags


def test_a_bad_choice_is_refused(monkeypatch):
    monkeypatch.setenv(cpu_codegen.ENV_VAR, "fast")
    with pytest.raises(ValueError, match="expected 2 or default"):
        cpu_codegen.use_level_2_on_cpu()


def test_the_level_reaches_xla_before_a_backend_starts():
    """A fresh process: importing pghrl_jax sets the flag, and XLA's CPU backend then starts with
    it (XLA aborts on a flag it does not know)."""
    code = (
        "import os, pghrl_jax, jax; jax.numpy.ones(1).block_until_ready(); "
        "print(pghrl_jax.CPU_OPT_LEVEL, os.environ['XLA_FLAGS'])"
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env.update(JAX_PLATFORMS="cpu", PGHRL_COMPILE_CACHE="off")
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["2", "--xla_backend_optimization_level=2"]
