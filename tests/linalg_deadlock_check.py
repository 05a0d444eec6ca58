"""Two batched Cholesky factorisations and two batched triangular solves in independent branches
of one jitted program, on 2 CPU cores: the pattern of every batched MJX step (mass matrix and
Newton solver). With jaxlib's LAPACK kernels both XLA pool threads block inside the kernels and
the process hangs (pghrl_jax/cpu_linalg.py); with pghrl_jax imported it finishes in seconds.

    python tests/linalg_deadlock_check.py              # prints "finished" or hangs
    PGHRL_CPU_LINALG=lapack python tests/linalg_deadlock_check.py   # jaxlib's kernels: hangs
"""

import os

if hasattr(os, "sched_setaffinity"):  # XLA sizes its intra-op pool from the CPUs it may use
    os.sched_setaffinity(0, sorted(os.sched_getaffinity(0))[:2])
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import pghrl_jax  # noqa: F401,E402  (registers the CPU lowerings before anything is traced)

BATCH, SIZE, CALLS = 4096, 8, 50


@jax.jit
def two_branches(a, b, rhs):
    fa, fb = jax.scipy.linalg.cho_factor(a), jax.scipy.linalg.cho_factor(b)
    return jax.scipy.linalg.cho_solve(fa, rhs).sum() + jax.scipy.linalg.cho_solve(fb, rhs).sum()


m = jax.random.normal(jax.random.PRNGKey(0), (BATCH, SIZE, SIZE))
spd = m @ jnp.swapaxes(m, -1, -2) + SIZE * jnp.eye(SIZE)
rhs = jnp.ones((BATCH, SIZE, 1))
for _ in range(CALLS):
    two_branches(spd, 2 * spd, rhs).block_until_ready()
print(
    f"finished {CALLS} calls on {len(os.sched_getaffinity(0))} CPU(s), linalg: {pghrl_jax.CPU_LINALG}",
    flush=True,
)
