"""Batched Cholesky factorisations and triangular solves on the CPU without LAPACK's pool fan-out.

jaxlib's CPU LAPACK kernels (``potrf``, ``trsm`` and others) split a batch into tasks on XLA's
intra-op thread pool and block until those tasks finish (``jax::ParallelBatchMap``). XLA's thunk
executor runs independent thunks concurrently on that same pool, so when as many such kernels
run at once as the pool has threads (2 on a 2-core machine), each waits for tasks that no free
thread can run: the process deadlocks at 0 % CPU. MJX factors the mass matrix and the Newton
solver's Hessian with ``cho_factor`` / ``cho_solve``, so every batched MJX program on the CPU
holds these kernels; the sweep's final evaluation hung in them (docs/research_log.md).

``use_xla_linalg_on_cpu`` gives ``cholesky_p`` and ``triangular_solve_p`` the lowering JAX
uses on every platform without LAPACK: XLA's own ``cholesky`` / ``triangular_solve`` HLO ops,
which XLA expands into loops inside the program (no custom call, no pool re-entry). GPU
lowerings are untouched. ``PGHRL_CPU_LINALG=lapack`` keeps jaxlib's kernels (to measure them).
"""

from __future__ import annotations

import os

from jax.interpreters import mlir

ENV_VAR = "PGHRL_CPU_LINALG"
CHOICES = ("xla", "lapack")


def choice() -> str:
    """The CPU linear-algebra lowering this process asks for: ``xla`` (default) or ``lapack``."""
    value = os.environ.get(ENV_VAR, "xla").strip().lower() or "xla"
    if value not in CHOICES:
        raise ValueError(f"{ENV_VAR}={value!r}: expected one of {', '.join(CHOICES)}")
    return value


def use_xla_linalg_on_cpu() -> str:
    """Register XLA's HLO lowerings of Cholesky and triangular solve for the CPU; returns the
    choice made. Lowerings are looked up when a program is lowered, so this must run before the
    first MJX program is traced (pghrl_jax/__init__.py calls it on import)."""
    if choice() == "lapack":
        return "lapack"
    try:  # JAX's platform-independent rules: plain HLO ops (jax >= 0.10, < 0.12 as pinned)
        from jax._src.lax.linalg import (
            _cholesky_lowering,
            _triangular_solve_lowering,
            cholesky_p,
            triangular_solve_p,
        )
    except ImportError as exc:  # a jax without them: say so rather than risk the deadlock
        raise ImportError(f"pghrl_jax.cpu_linalg: this jax lacks {exc.name}; set {ENV_VAR}=lapack "
                          "to run with jaxlib's LAPACK kernels (may deadlock on few cores)") from exc
    mlir.register_lowering(cholesky_p, _cholesky_lowering, platform="cpu")
    mlir.register_lowering(triangular_solve_p, _triangular_solve_lowering, platform="cpu")
    return "xla"
