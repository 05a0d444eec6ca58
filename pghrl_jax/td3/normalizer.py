"""Running observation mean/std (Chan et al.'s parallel merge), pure and device-aware.

With ``axis_name`` the batch statistics are summed over that mapped axis first, so every
device holds the same normaliser after an update, as if it had seen all devices' batches.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

# Added to the variance: a constant feature (std 0) is divided by 1e-4, then clipped.
VARIANCE_EPSILON = 1e-8


@struct.dataclass
class NormalizerState:
    count: jax.Array  # float32 (): observations seen
    mean: jax.Array  # (obs_size,)
    m2: jax.Array  # (obs_size,): sum of squared deviations from the mean

    @property
    def variance(self) -> jax.Array:
        return jnp.where(self.count > 0, self.m2 / jnp.maximum(self.count, 1.0), 1.0)


def normalizer_init(size: int) -> NormalizerState:
    return NormalizerState(
        count=jnp.zeros((), jnp.float32),
        mean=jnp.zeros((size,), jnp.float32),
        m2=jnp.zeros((size,), jnp.float32),
    )


def normalizer_update(
    state: NormalizerState,
    batch: jax.Array,
    mask: jax.Array | None = None,
    axis_name: str | None = None,
) -> NormalizerState:
    """Fold a batch (..., obs_size) into the running statistics; rows with mask 0 are ignored."""
    x = batch.reshape(-1, batch.shape[-1]).astype(jnp.float32)
    w = jnp.ones(x.shape[:1], jnp.float32) if mask is None else mask.reshape(-1).astype(jnp.float32)
    x = jnp.where(w[:, None] > 0, x, 0.0)  # a masked NaN row must not poison the sums

    def total(v):
        return v if axis_name is None else jax.lax.psum(v, axis_name)

    n_b = total(jnp.sum(w))
    mean_b = total(jnp.sum(w[:, None] * x, axis=0)) / jnp.maximum(n_b, 1.0)
    m2_b = total(jnp.sum(w[:, None] * (x - mean_b) ** 2, axis=0))

    n = state.count + n_b
    delta = mean_b - state.mean
    safe_n = jnp.maximum(n, 1.0)
    mean = state.mean + delta * (n_b / safe_n)
    m2 = state.m2 + m2_b + delta**2 * (state.count * n_b / safe_n)
    return NormalizerState(count=n, mean=mean, m2=m2)


def normalizer_reweight(state: NormalizerState, count: float) -> NormalizerState:
    """The same mean and variance, counted as at most ``count`` observations.

    Fine-tuning on a new task can start from the source task's statistics as a prior of this
    weight (TD3Config.finetune_normalizer_count, 65,536 by default), so the new task's own
    observations take over after a few times ``count`` of them, in every feature at once.
    """
    new_count = jnp.minimum(state.count, jnp.asarray(count, jnp.float32))
    scale = jnp.where(state.count > 0, new_count / jnp.maximum(state.count, 1.0), 0.0)
    return NormalizerState(count=new_count, mean=state.mean, m2=state.m2 * scale)


def normalizer_refit_misfits(
    state: NormalizerState, batch: jax.Array, max_rms: float
) -> NormalizerState:
    """Features the statistics cannot represent take ``batch``'s mean and variance.

    A feature misfits when ``batch``'s values, normalised by ``state``, have a root-mean-square
    above ``max_rms`` (a mean shift, a wider spread, or both). Fine-tuning on a new task can refit
    only those (the lift target's height in relocation: RMS 44; TD3Config.finetune_refit_rms, off
    by default) and keep every other feature's statistics, so the inherited actor sees its
    familiar inputs where the tasks agree. The count is unchanged: a refitted feature then moves
    as slowly as the rest (it learned less than re-weighting: docs/research_log.md).
    """
    x = batch.reshape(-1, batch.shape[-1]).astype(jnp.float32)
    std = jnp.sqrt(state.variance + VARIANCE_EPSILON)
    rms = jnp.sqrt(jnp.mean(((x - state.mean) / std) ** 2, axis=0))
    misfit = (rms > max_rms) & (state.count > 0)
    mean_b, var_b = jnp.mean(x, axis=0), jnp.var(x, axis=0)
    return NormalizerState(
        count=state.count,
        mean=jnp.where(misfit, mean_b, state.mean),
        m2=jnp.where(misfit, var_b * state.count, state.m2),
    )


def normalize(state: NormalizerState, x: jax.Array, clip: float) -> jax.Array:
    std = jnp.sqrt(state.variance + VARIANCE_EPSILON)
    return jnp.clip((x - state.mean) / std, -clip, clip)
