"""A fixed-capacity circular replay buffer as a pure-JAX pytree.

Insertion takes a ``valid`` mask and writes only the valid rows, packed contiguously, so a
dropped transition (e.g. one whose physics produced NaN) never occupies a slot and can never
be sampled. Sampling is uniform with replacement over the filled part.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transition:
    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array  # the observation the transition reached (pre-reset for finished episodes)
    discount: jax.Array  # 0.0 when the episode terminated, 1.0 otherwise (time-outs bootstrap)


@struct.dataclass
class ReplayState:
    data: Transition  # every leaf has a leading capacity axis
    position: jax.Array  # int32 (): next slot to write
    size: jax.Array  # int32 (): filled slots, <= capacity

    @property
    def capacity(self) -> int:
        return jax.tree_util.tree_leaves(self.data)[0].shape[0]


def transition_spec(observation_size: int, action_size: int) -> Transition:
    """One zero transition, the template for buffer leaves."""
    return Transition(
        obs=jnp.zeros((observation_size,), jnp.float32),
        action=jnp.zeros((action_size,), jnp.float32),
        reward=jnp.zeros((), jnp.float32),
        next_obs=jnp.zeros((observation_size,), jnp.float32),
        discount=jnp.zeros((), jnp.float32),
    )


def replay_init(capacity: int, example: Transition) -> ReplayState:
    if capacity < 1:
        raise ValueError(f"replay capacity must be >= 1, got {capacity}")
    data = jax.tree_util.tree_map(lambda x: jnp.zeros((capacity,) + x.shape, x.dtype), example)
    return ReplayState(data=data, position=jnp.zeros((), jnp.int32), size=jnp.zeros((), jnp.int32))


def replay_insert(state: ReplayState, batch: Transition, valid: jax.Array) -> ReplayState:
    """Write the rows of ``batch`` whose ``valid`` is true at the write position, in order."""
    capacity = state.capacity
    n = valid.shape[0]
    if n > capacity:
        raise ValueError(
            f"cannot insert {n} transitions at once into a buffer of capacity {capacity}"
        )
    valid = valid > 0.5 if valid.dtype != jnp.bool_ else valid
    offsets = jnp.cumsum(valid.astype(jnp.int32)) - 1
    slots = jnp.where(valid, (state.position + offsets) % capacity, capacity)  # capacity: dropped
    data = jax.tree_util.tree_map(
        lambda buf, x: buf.at[slots].set(x.astype(buf.dtype), mode="drop"), state.data, batch
    )
    count = jnp.sum(valid.astype(jnp.int32))
    return ReplayState(
        data=data,
        position=(state.position + count) % capacity,
        size=jnp.minimum(state.size + count, capacity),
    )


def replay_sample(state: ReplayState, rng: jax.Array, batch_size: int) -> Transition:
    """Uniform sample with replacement from the filled slots. An empty buffer yields slot 0 (zeros);
    the trainer never updates before its warm-up has filled the buffer."""
    idx = jax.random.randint(rng, (batch_size,), 0, jnp.maximum(state.size, 1))
    return jax.tree_util.tree_map(lambda buf: buf[idx], state.data)
