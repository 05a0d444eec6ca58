"""pghrl_jax.cpu_linalg: Cholesky and triangular solves on the CPU as loops inside the program (no LAPACK
custom call that can deadlock XLA's thread pool), against numpy in float64."""

import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import pghrl_jax

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CHECK = os.path.join(REPO, "tests", "linalg_deadlock_check.py")
# The check finishes in about 10 s on 2 busy cores; the unfixed lowering never finishes.
CHECK_TIMEOUT = 120


def _spd(rng, batch, n):
    m = rng.standard_normal((batch, n, n))
    return m @ np.swapaxes(m, -1, -2) + n * np.eye(n)


def test_cpu_programs_hold_no_lapack_cholesky_or_triangular_solve():
    assert pghrl_jax.CPU_LINALG == "loop"
    a = jnp.asarray(_spd(np.random.default_rng(0), 3, 5), jnp.float32)
    fn = jax.jit(lambda a, b: jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(a), b))
    text = fn.lower(a, jnp.ones((3, 5, 2))).compile().as_text()
    for kernel in ("potrf", "trsm"):
        assert kernel not in text, f"a LAPACK {kernel} custom call is back in a CPU program"


@pytest.mark.parametrize("n", [3, 9, 16])
def test_cholesky_and_solves_match_numpy_float64(n):
    rng = np.random.default_rng(n)
    a = _spd(rng, 64, n)
    b = rng.standard_normal((64, n, 2))
    lower = np.linalg.cholesky(a)
    c, low = jax.scipy.linalg.cho_factor(jnp.asarray(a, jnp.float32), lower=True)
    x = jax.scipy.linalg.cho_solve((c, low), jnp.asarray(b, jnp.float32))
    np.testing.assert_allclose(np.tril(np.asarray(c)), lower, rtol=2e-5, atol=2e-5)
    np.testing.assert_allclose(np.asarray(x), np.linalg.solve(a, b), rtol=1e-4, atol=1e-4)
    y = jax.scipy.linalg.solve_triangular(
        jnp.asarray(lower, jnp.float32), jnp.asarray(b, jnp.float32), lower=True, trans=1
    )
    np.testing.assert_allclose(
        np.asarray(y), np.linalg.solve(np.swapaxes(lower, -1, -2), b), rtol=1e-4, atol=1e-4
    )


@pytest.mark.parametrize("left_side", [True, False])
@pytest.mark.parametrize("lower", [True, False])
@pytest.mark.parametrize("transpose_a", [False, True])
@pytest.mark.parametrize("unit_diagonal", [False, True])
def test_every_triangular_solve_form_matches_numpy(left_side, lower, transpose_a, unit_diagonal):
    rng = np.random.default_rng(7)
    n, k = 6, 3
    a = rng.standard_normal((4, n, n)) + 4 * np.eye(
        n
    )  # the other triangle holds numbers too: unread
    b = rng.standard_normal((4, n, k) if left_side else (4, k, n))
    tri = np.tril(a) if lower else np.triu(a)
    if unit_diagonal:  # the solver reads no diagonal: the reference's is ones
        tri = tri * (1 - np.eye(n)) + np.eye(n)
    op = np.swapaxes(tri, -1, -2) if transpose_a else tri
    want = (
        np.linalg.solve(op, b)
        if left_side
        else np.swapaxes(np.linalg.solve(np.swapaxes(op, -1, -2), np.swapaxes(b, -1, -2)), -1, -2)
    )
    got = jax.lax.linalg.triangular_solve(
        jnp.asarray(a, jnp.float32),
        jnp.asarray(b, jnp.float32),
        left_side=left_side,
        lower=lower,
        transpose_a=transpose_a,
        unit_diagonal=unit_diagonal,
    )
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-4, atol=1e-4)


def test_not_positive_definite_gives_nan_as_lapack_does():
    a = jnp.array([[[1.0, 2.0], [2.0, 1.0]], [[2.0, 0.5], [0.5, 1.0]]])
    c = np.asarray(jnp.linalg.cholesky(a))
    assert np.isnan(c[0]).any() and np.isfinite(c[1]).all()


def _run_check(**env):
    return subprocess.run(
        [sys.executable, CHECK],
        capture_output=True,
        text=True,
        timeout=CHECK_TIMEOUT,
        env={**os.environ, **env},
        cwd=REPO,
    )


def test_two_concurrent_batched_factorisations_finish_on_two_cores():
    """The sweep's final evaluation hung here (both pool threads inside LAPACK): red by timeout."""
    got = _run_check()
    assert got.returncode == 0, got.stderr[-2000:]
    assert "finished" in got.stdout and "linalg: loop" in got.stdout


@pytest.mark.slow
def test_lapack_kernels_deadlock_on_two_cores():
    """The cause, shown: with jaxlib's kernels the same program never finishes."""
    with pytest.raises(subprocess.TimeoutExpired):
        subprocess.run(
            [sys.executable, CHECK],
            capture_output=True,
            timeout=60,
            env={**os.environ, "PGHRL_CPU_LINALG": "lapack"},
            cwd=REPO,
        )
