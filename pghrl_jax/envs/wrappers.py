"""Batching and auto-reset that re-samples every episode.

Brax's and Playground's auto-reset wrappers return an env to a cached first state, which loses
per-episode randomisation (cube size, pose, targets), and they drop the true final observation
that an off-policy learner needs to bootstrap truncated episodes. This wrapper instead calls the
env's own ``reset`` with a fresh key for every env that finished, and keeps the pre-reset
observation in ``info["final_obs"]``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from pghrl_jax.envs.base import Env, State


def _select(done: jax.Array, fresh, old):
    def pick(a, b):
        d = jnp.reshape(done, done.shape + (1,) * (a.ndim - done.ndim))
        return jnp.where(d > 0.5, a, b)

    return jax.tree_util.tree_map(pick, fresh, old)


class BatchedAutoReset:
    """``num_envs`` copies of ``env`` stepped with ``vmap``; finished envs are re-sampled.

    ``step`` returns the post-reset state, except ``reward``, ``done`` and ``metrics``, which
    describe the transition that just happened, and ``info["final_obs"]``, the observation the
    transition actually reached (equal to ``obs`` for envs that did not finish).
    """

    def __init__(self, env: Env, num_envs: int):
        if num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        self.env = env
        self.num_envs = num_envs

    @property
    def observation_size(self) -> int:
        return self.env.observation_size

    @property
    def action_size(self) -> int:
        return self.env.action_size

    @property
    def episode_length(self) -> int:
        return self.env.episode_length

    def reset(self, rng: jax.Array, params=None) -> State:
        """Fresh envs; ``params`` (unbatched, None: the env's defaults) are every env's."""
        keys = jax.random.split(rng, self.num_envs)
        params = self.env.default_params if params is None else params
        batched = jax.tree_util.tree_map(
            lambda x: jnp.broadcast_to(jnp.asarray(x), (self.num_envs,) + jnp.shape(x)), params
        )
        state = jax.vmap(self.env.reset)(keys, batched)
        info = dict(state.info)
        info["final_obs"] = state.obs
        return state.replace(info=info)

    def step(self, state: State, action: jax.Array) -> State:
        if action.shape != (self.num_envs, self.env.action_size):
            raise ValueError(
                f"action has shape {tuple(action.shape)}; expected "
                f"({self.num_envs}, {self.env.action_size})"
            )
        info = dict(state.info)
        info.pop("final_obs", None)
        nstate = jax.vmap(self.env.step)(state.replace(info=info), action)
        keys = jax.vmap(lambda k: jax.random.split(k))(nstate.info["rng"])
        step_keys, reset_keys = keys[:, 0], keys[:, 1]
        # A finished env starts its next episode with the same runtime params (e.g. reward variant);
        # the env may let it depend on the episode just finished (Env.next_episode).
        fresh = jax.vmap(self.env.next_episode)(reset_keys, state.info["params"], nstate)
        ninfo = dict(nstate.info)
        ninfo["rng"] = step_keys
        nstate = nstate.replace(info=ninfo)
        done = nstate.done
        merged_data = _select(done, fresh.data, nstate.data)
        merged_obs = _select(done, fresh.obs, nstate.obs)
        merged_info = _select(done, {k: fresh.info[k] for k in ninfo}, ninfo)
        # Transition flags describe the step that happened, not the fresh episode.
        for key in ("truncated", "invalid"):
            if key in ninfo:
                merged_info[key] = ninfo[key]
        merged_info["final_obs"] = nstate.obs
        return nstate.replace(data=merged_data, obs=merged_obs, info=merged_info)
