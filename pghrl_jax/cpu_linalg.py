"""Batched Cholesky factorisations and triangular solves on the CPU without LAPACK's pool fan-out.

jaxlib's CPU LAPACK kernels (``potrf``, ``trsm`` and others) split a batch into tasks on XLA's
intra-op thread pool and block until those tasks finish (``jax::ParallelBatchMap``). XLA's thunk
executor runs independent thunks concurrently on that same pool, so when as many such kernels
run at once as the pool has threads (2 on a 2-core machine), each waits for tasks that no free
thread can run: the process deadlocks at 0 % CPU. MJX factors the mass matrix and the Newton
solver's Hessian with ``cho_factor`` / ``cho_solve``, so every batched MJX program on the CPU
holds these kernels; the sweep's final evaluation hung in them (docs/research_log.md).

``use_loop_linalg_on_cpu`` lowers ``cholesky_p`` and ``triangular_solve_p`` on the CPU to
column loops inside the program instead (``lax.fori_loop``, one column or row per iteration,
batched over the leading axes): no custom call, so nothing re-enters the pool. For MJX's small
matrices (the dofs of the arm, hand and cube) they run at LAPACK's speed and compile in well
under a second, where XLA's own ``cholesky`` op (its expander) ran ~10x slower
(docs/research_log.md). GPU lowerings are untouched. ``PGHRL_CPU_LINALG=lapack`` keeps jaxlib's
kernels (to measure them; jaxlib 0.11 did not deadlock in the same check).
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
from jax import lax
from jax.interpreters import mlir

ENV_VAR = "PGHRL_CPU_LINALG"
CHOICES = ("loop", "lapack")


def choice() -> str:
    """The CPU linear-algebra lowering this process asks for: ``loop`` (default) or ``lapack``."""
    value = os.environ.get(ENV_VAR, "loop").strip().lower() or "loop"
    if value not in CHOICES:
        raise ValueError(f"{ENV_VAR}={value!r}: expected one of {', '.join(CHOICES)}")
    return value


def cholesky_columns(a: jax.Array) -> jax.Array:
    """Lower Cholesky factor of each (..., n, n) matrix, a column per iteration (left-looking:
    column j = (A[:, j] - L L[j, :]^T) / L[j, j], where L's columns from j on are still zero).
    A matrix that is not positive definite gets NaN from its first bad pivot on, as LAPACK's."""
    n = a.shape[-1]
    rows = jnp.arange(n)

    def column(j, factor):
        row_j = lax.dynamic_index_in_dim(factor, j, axis=-2, keepdims=False)
        v = lax.dynamic_index_in_dim(a, j, axis=-1, keepdims=False)
        v = v - jnp.einsum("...ik,...k->...i", factor, row_j)
        pivot = jnp.sqrt(lax.dynamic_index_in_dim(v, j, axis=-1, keepdims=False))
        col = jnp.where(rows >= j, v / pivot[..., None], 0.0)
        return lax.dynamic_update_index_in_dim(factor, col[..., None], j, axis=-1)

    return lax.fori_loop(0, n, column, jnp.zeros_like(a))


def triangular_solve_rows(a, b, *, left_side, lower, transpose_a, conjugate_a, unit_diagonal):
    """``lax.linalg.triangular_solve`` for real matrices, a row of the solution per iteration.
    Only ``a``'s triangle is read: rows not yet solved are zero, so a full-row product sees just
    the solved part."""
    if transpose_a:  # op(a) = a^T: the other triangle
        a, lower = jnp.swapaxes(a, -1, -2), not lower
    if not left_side:  # x a = b  <=>  a^T x^T = b^T
        a, lower, b = jnp.swapaxes(a, -1, -2), not lower, jnp.swapaxes(b, -1, -2)
    m = a.shape[-1]

    def row(step, x):
        i = step if lower else m - 1 - step  # forward or backward substitution
        a_i = lax.dynamic_index_in_dim(a, i, axis=-2, keepdims=False)  # (..., m)
        r = lax.dynamic_index_in_dim(b, i, axis=-2, keepdims=False) - jnp.einsum(
            "...k,...kn->...n", a_i, x
        )
        if not unit_diagonal:
            r = r / lax.dynamic_index_in_dim(a_i, i, axis=-1, keepdims=True)
        return lax.dynamic_update_index_in_dim(x, r[..., None, :], i, axis=-2)

    x = lax.fori_loop(0, m, row, jnp.zeros_like(b))
    return jnp.swapaxes(x, -1, -2) if not left_side else x


def _real(lowering, fallback):
    """``lowering`` for real dtypes, jax's own HLO rule ``fallback`` for complex ones."""

    def rule(ctx, *args, **params):
        if jnp.issubdtype(ctx.avals_in[0].dtype, jnp.complexfloating):
            return fallback(ctx, *args, **params)
        return lowering(ctx, *args, **params)

    return rule


def use_loop_linalg_on_cpu() -> str:
    """Register the loop lowerings of Cholesky and triangular solve for the CPU; returns the
    choice made. Lowerings are looked up when a program is lowered, so this must run before the
    first MJX program is traced (pghrl_jax/__init__.py calls it on import)."""
    if choice() == "lapack":
        return "lapack"
    try:  # the primitives, and jax's HLO rules for complex inputs (jax >= 0.10, < 0.12 as pinned)
        from jax._src.lax.linalg import (
            _cholesky_lowering,
            _triangular_solve_lowering,
            cholesky_p,
            triangular_solve_p,
        )
    except ImportError as exc:  # a jax without them: say so rather than risk the deadlock
        raise ImportError(
            f"pghrl_jax.cpu_linalg: this jax lacks {exc.name}; set {ENV_VAR}=lapack "
            "to run with jaxlib's LAPACK kernels (may deadlock on few cores)"
        ) from exc
    chol = mlir.lower_fun(cholesky_columns, multiple_results=False)
    solve = mlir.lower_fun(triangular_solve_rows, multiple_results=False)
    mlir.register_lowering(cholesky_p, _real(chol, _cholesky_lowering), platform="cpu")
    mlir.register_lowering(
        triangular_solve_p, _real(solve, _triangular_solve_lowering), platform="cpu"
    )
    return "loop"
