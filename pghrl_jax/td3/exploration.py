"""Exploration noise: each env's unit-variance noise process, scaled by its episode's std.

Correlation 0 is TD3's white Gaussian noise. With correlation rho the noise is an AR(1) process,
n' = rho n + sqrt(1 - rho^2) e with e ~ N(0, 1), stationary at unit variance, so a deviation
lasts about 1 / (1 - rho) env steps. Why: under delta-position control a white perturbation
averages out within a few steps, and a policy that drives a joint hard one way (fingers held
open against their limit) never explores the other side of it (docs/research_log.md).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def initial_noise(key: jax.Array, shape: tuple[int, ...], correlation: float) -> jax.Array | None:
    """The process's first state: a stationary draw, or None for white noise (no state kept)."""
    return jax.random.normal(key, shape) if correlation > 0 else None


def next_noise(
    noise: jax.Array | None, key: jax.Array, shape: tuple[int, ...], correlation: float
) -> jax.Array:
    """Unit-variance noise of this env step, continuing ``noise`` (the last step's) if kept."""
    fresh = jax.random.normal(key, shape)
    if noise is None:
        return fresh
    return correlation * noise + jnp.sqrt(1.0 - correlation**2) * fresh
