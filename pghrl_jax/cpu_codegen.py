"""XLA's CPU backend at LLVM optimisation level 2 instead of its default 3, on CPU-only machines.

At level 3 the MJX env step runs about 3.5x slower on the CPU than at level 2 (6,400 env steps
of 64 envs: 38 s against 11 s, compile 28 s against 26 s; docs/research_log.md), and the main
job takes twice as long. The level is one of XLA's debug options, read from ``XLA_FLAGS`` when
the first backend starts, and the same option steers the GPU compiler's LLVM passes; so it is
set only where no accelerator plugin is installed (or ``JAX_PLATFORMS=cpu``), before any
backend starts, and never over a level the user set. ``PGHRL_CPU_OPT_LEVEL=default`` keeps
XLA's own level.
"""

from __future__ import annotations

import importlib.metadata
import importlib.util
import os

ENV_VAR = "PGHRL_CPU_OPT_LEVEL"
FLAG = "--xla_backend_optimization_level"
LEVEL = 2


def cpu_only() -> bool:
    """Whether this process can only run on the CPU: JAX_PLATFORMS says so, or no plugin
    (CUDA, ROCm, TPU) is installed."""
    platforms = os.environ.get("JAX_PLATFORMS", "").strip().lower()
    if platforms:
        return platforms == "cpu"
    plugins = list(importlib.metadata.entry_points(group="jax_plugins"))
    return not plugins and importlib.util.find_spec("jax_plugins") is None


def use_level_2_on_cpu() -> str | None:
    """Add ``--xla_backend_optimization_level=2`` to XLA_FLAGS on a CPU-only machine; returns the
    level in force, or None where XLA keeps its own."""
    choice = os.environ.get(ENV_VAR, "2").strip().lower()
    if choice not in ("2", "default"):
        raise ValueError(f"{ENV_VAR}={choice!r}: expected 2 or default")
    flags = os.environ.get("XLA_FLAGS", "")
    for part in flags.split():
        if part.startswith(FLAG + "="):
            return part.split("=", 1)[1]  # the user's own level wins
    if choice == "default" or not cpu_only():
        return None
    os.environ["XLA_FLAGS"] = f"{flags} {FLAG}={LEVEL}".strip()
    return str(LEVEL)
