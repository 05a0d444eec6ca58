"""The compiled TD3 program: one training step, epochs as ``lax.scan``, members (seeds, or
variants x seeds) vmapped, envs and batches sharded over local devices.

One training step: every env acts once (uniform random actions during the warm-up, else the
actor plus per-env Gaussian noise), the transitions enter the replay buffer (invalid ones
dropped), then ``updates_per_step`` gradient updates run. Clipped double-Q, target policy
smoothing and the delayed actor/target update follow Fujimoto et al. (2018).

Layout of the state (``TrainingState``), and why:

- ``counters``: scalars shared by all members and devices. All members step in lockstep, so
  keeping them outside the member ``vmap`` lets the warm-up and policy-delay branches stay real
  ``lax.cond``s (a batched predicate would turn them into selects that compute both sides).
- ``agent``: per member, replicated over devices (params, targets, optimiser states,
  normaliser, rng). Gradients and normaliser statistics are averaged/summed over devices.
- ``collect`` and ``replay``: per member, sharded over devices along the env / buffer axis.
  Each member's envs carry its env runtime params (``info["params"]``: for MICO its reward
  variant as arrays), so one program trains several variants.

Device-local randomness is the replicated key folded with the device index, so a run on one
device draws the same numbers for device 0 as a run with more devices.

The devices may be those of several processes (``pghrl_jax.distributed``): the mesh is global
and each process steps its own devices' envs. With ``member_shards`` > 1 the mesh is 2-D
(``MEMBERS`` x ``AXIS``): the members are split over ``member_shards`` device groups, each
group data-parallel over its devices as above, with no collectives between groups; put one
group per host and only the hosts' own devices average gradients.
"""

from __future__ import annotations

import concurrent.futures
import functools
import math
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from pghrl_jax.envs.base import Env, State
from pghrl_jax.envs.wrappers import BatchedAutoReset
from pghrl_jax.td3 import ahead
from pghrl_jax.td3 import checkpoint as ckpt
from pghrl_jax.td3.config import TD3Config, program_config
from pghrl_jax.td3.evaluate import broadcast_params, evaluate_agents, make_policy
from pghrl_jax.td3.exploration import initial_noise, next_noise
from pghrl_jax.td3.losses import actor_loss, critic_loss, td3_target
from pghrl_jax.td3.networks import TD3Networks, make_networks
from pghrl_jax.td3.normalizer import normalize, normalizer_init, normalizer_update
from pghrl_jax.td3.replay import (
    ReplayState,
    Transition,
    replay_init,
    replay_insert,
    replay_sample,
    transition_spec,
)
from pghrl_jax.td3.state import AgentState, CollectState, Counters, TrainingState

AXIS = "data"
MEMBERS = "members"  # the mesh axis members are split over (member_shards > 1 only)
EPISODE_END_PREFIX = "episode_end/"
REQUIRED_INFO_KEYS = ("truncated", "invalid", "rng", "params")


def polyak_update(target, online, tau: float):
    """target <- tau * online + (1 - tau) * target, leaf by leaf."""
    return optax.incremental_update(online, target, tau)


def make_optimizer(learning_rate: float, config: TD3Config) -> optax.GradientTransformation:
    adam = (
        optax.adamw(learning_rate, weight_decay=config.weight_decay)
        if config.weight_decay > 0
        else optax.adam(learning_rate)
    )
    if config.max_grad_norm is None:
        return adam
    return optax.chain(optax.clip_by_global_norm(config.max_grad_norm), adam)


def _device_key(key: jax.Array) -> jax.Array:
    return jax.random.fold_in(key, jax.lax.axis_index(AXIS))


class TD3Program:
    """Everything compiled for one (env, config, num_envs, devices): init, epoch, update, eval.

    Pure functions of explicit state; ``train`` drives them. Built once per combination and
    cached, so repeated ``train`` calls (tests, sweeps) reuse compiled executables.
    """

    def __init__(
        self,
        env: Env,
        config: TD3Config,
        num_envs: int,
        devices: Sequence[jax.Device],
        member_shards: int = 1,
    ):
        if member_shards < 1 or len(devices) % member_shards:
            raise ValueError(
                f"member_shards ({member_shards}) must divide the number of devices "
                f"({len(devices)})"
            )
        num_devices = len(devices) // member_shards  # along the env / buffer axis
        _check_divisible(num_envs, config, num_devices)
        self.member_shards = member_shards
        self.env = env
        self.config = config
        self.num_envs = num_envs
        self.num_devices = num_devices
        self.local_envs = num_envs // num_devices
        self.local_batch = config.batch_size // num_devices
        self.local_capacity = config.buffer_size // num_devices
        self.random_action_train_steps = math.ceil(config.learning_starts / num_envs)
        self.warmup_train_steps = max(1, math.ceil(config.learning_starts / num_envs))
        self.mesh = _mesh(devices, member_shards)
        self.networks: TD3Networks = make_networks(config, env.observation_size, env.action_size)
        self.policy = make_policy(self.networks, config)
        self.actor_optimizer = make_optimizer(config.actor_learning_rate, config)
        self.critic_optimizer = make_optimizer(config.critic_learning_rate, config)
        abstract = self._state_shapes(1)
        self._check_env_state(abstract.collect.env_state)
        self.specs = self._state_specs(abstract)
        self.shardings = self._shardings(self.specs)
        self._init_jit = jax.jit(self._init_state, out_shardings=self.shardings)
        self._epoch_jits: dict[int, Any] = {}
        self._compiled_epochs: dict[tuple, Any] = {}
        self._pending_epochs: dict[tuple, concurrent.futures.Future] = {}
        self._evals: dict[tuple, Any] = {}

    # ----- state construction -------------------------------------------------------------

    def _init_agent(self, key: jax.Array) -> AgentState:
        init_key, rng = jax.random.split(key)
        actor_params, critic_params = self.networks.init(init_key)
        return AgentState(
            actor_params=actor_params,
            critic_params=critic_params,
            target_actor_params=actor_params,
            target_critic_params=critic_params,
            actor_opt_state=self.actor_optimizer.init(actor_params),
            critic_opt_state=self.critic_optimizer.init(critic_params),
            normalizer=normalizer_init(self.env.observation_size),
            rng=rng,
        )

    def _init_seed(self, seed_key: jax.Array, env_params):
        agent_key, env_key, scale_key = jax.random.split(seed_key, 3)
        c = self.config
        env_state = BatchedAutoReset(self.env, self.num_envs).reset(env_key, env_params)
        collect = CollectState(
            env_state=env_state,
            noise_scale=jax.random.uniform(
                scale_key,
                (self.num_envs,),
                minval=c.exploration_noise_min,
                maxval=c.exploration_noise_max,
            ),
            episode_return=jnp.zeros((self.num_envs,), jnp.float32),
            episode_length=jnp.zeros((self.num_envs,), jnp.int32),
            # Its own key from scale_key: white-noise runs keep their random streams.
            noise=initial_noise(
                jax.random.fold_in(scale_key, 1),
                (self.num_envs, self.env.action_size),
                c.exploration_noise_correlation,
            ),
        )
        return self._init_agent(agent_key), collect, self._empty_replay()

    def _empty_replay(self) -> ReplayState:
        example = transition_spec(self.env.observation_size, self.env.action_size)
        replay = replay_init(self.local_capacity * self.num_devices, example)
        pointer = jnp.zeros((self.num_devices,), jnp.int32)
        return replay.replace(position=pointer, size=pointer)

    def _init_state(
        self,
        seed_keys: jax.Array,
        env_params,
        random_action_train_steps: jax.Array,
        actor_frozen_train_steps: jax.Array,
    ) -> TrainingState:
        agent, collect, replay = jax.vmap(self._init_seed)(seed_keys, env_params)
        zero = jnp.zeros((), jnp.int32)
        counters = Counters(
            train_steps=zero,
            update_steps=zero,
            buffer_train_steps=zero,
            random_action_train_steps=random_action_train_steps,
            actor_frozen_train_steps=actor_frozen_train_steps,
        )
        return TrainingState(counters=counters, agent=agent, collect=collect, replay=replay)

    def _state_shapes(self, num_seeds: int) -> TrainingState:
        """ShapeDtypeStructs of ``_init_state``'s result (nothing computed)."""
        counter = jnp.zeros((), jnp.int32)
        params = broadcast_params(self.env, None, num_seeds)
        return jax.eval_shape(
            self._init_state, jnp.zeros((num_seeds, 2), jnp.uint32), params, counter, counter
        )

    def init(
        self,
        seeds: Sequence[int],
        env_params=None,
        *,
        random_warmup: bool = True,
        critic_warmup_env_steps: int = 0,
    ) -> TrainingState:
        """Fresh state of one member per entry of ``seeds``; ``env_params`` their env runtime
        params (leading member axis; None: the env's defaults). ``random_warmup``: uniform random
        actions until learning starts (off when fine-tuning: the inherited policy fills the
        buffer). ``critic_warmup_env_steps`` > 0: the actor stays frozen for that many env steps
        after learning starts (a fresh critic)."""
        self.check_members(len(seeds))
        params = broadcast_params(self.env, env_params, len(seeds))
        random_steps = self.random_action_train_steps if random_warmup else 0
        # Updates start at step warmup_train_steps - 1 (see _train_step's ``learning``).
        frozen = (
            self.warmup_train_steps - 1 + math.ceil(critic_warmup_env_steps / self.num_envs)
            if critic_warmup_env_steps
            else 0
        )
        return self._init_jit(
            _seed_keys(seeds),
            params,
            jnp.asarray(random_steps, jnp.int32),
            jnp.asarray(frozen, jnp.int32),
        )

    def empty_replay(self, num_seeds: int) -> ReplayState:
        fn = jax.jit(
            lambda: jax.vmap(lambda _: self._empty_replay())(jnp.arange(num_seeds)),
            out_shardings=self.shardings.replay,
        )
        return fn()

    def abstract_state(self, num_seeds: int) -> TrainingState:
        """ShapeDtypeStructs with shardings, the restore target for checkpoints. Members are split
        over the member axis only where ``num_seeds`` divides into it (a group of a joint run may
        not): ``place`` then moves the joined members onto ``shardings``."""
        shapes = self._state_shapes(num_seeds)
        shardings = self.shardings
        if num_seeds % self.member_shards:
            shardings = self._shardings(self._state_specs(shapes, split_members=False))
        return jax.tree_util.tree_map(
            lambda a, s: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=s), shapes, shardings
        )

    def check_members(self, num_members: int) -> None:
        if num_members % self.member_shards:
            raise ValueError(
                f"{num_members} members do not split over member_shards="
                f"{self.member_shards}: train a multiple of it"
            )

    def replicated(self, tree):
        """``tree`` on every device of the mesh (every process can read it); as is without a
        member axis, where members are replicated already."""
        if self.member_shards == 1:
            return tree
        everywhere = NamedSharding(self.mesh, P())
        return jax.tree_util.tree_map(lambda x: jax.device_put(x, everywhere), tree)

    def conform(self, state: TrainingState) -> TrainingState:
        """``state`` with the shardings the compiled epochs take. Why: a compiled epoch returns
        zero-size leaves (MJX data holds some) replicated whatever its out_specs (JAX 0.10.2), and
        on more than one device the next call refuses them; they hold nothing to move."""
        if self.mesh.size == 1:
            return state

        def put(x, sharding):
            return jax.device_put(x, sharding) if x.size == 0 and x.sharding != sharding else x

        return jax.tree_util.tree_map(put, state, self.shardings)

    def _shardings(self, specs):
        return jax.tree_util.tree_map(
            lambda spec: NamedSharding(self.mesh, spec), specs, is_leaf=lambda x: isinstance(x, P)
        )

    def place(self, tree, shardings):
        return jax.tree_util.tree_map(jax.device_put, tree, shardings)

    def _state_specs(self, abstract: TrainingState, split_members: bool = True) -> TrainingState:
        members = MEMBERS if self.member_shards > 1 and split_members else None

        def everywhere(tree):
            return jax.tree_util.tree_map(lambda _: P(), tree)

        def per_member(tree):
            return jax.tree_util.tree_map(lambda _: P(members) if members else P(), tree)

        def split(tree):
            return jax.tree_util.tree_map(lambda _: P(members, AXIS), tree)

        return TrainingState(
            counters=everywhere(abstract.counters),
            agent=per_member(abstract.agent),
            collect=split(abstract.collect),
            replay=split(abstract.replay),
        )

    def _check_env_state(self, env_state: State) -> None:
        name = type(self.env).__name__
        missing = [k for k in REQUIRED_INFO_KEYS if k not in env_state.info]
        if missing:
            raise KeyError(
                f"{name}.reset must put info keys {missing} (see pghrl_jax/envs/base.py)"
            )
        if env_state.obs.shape[-1:] != (self.env.observation_size,):
            raise ValueError(
                f"{name} observations have shape {env_state.obs.shape[-1:]} but observation_size is "
                f"{self.env.observation_size}"
            )

    # ----- one training step (device-local view, all seeds) -----------------------------

    def _act(self, agent: AgentState, collect: CollectState, random_phase):
        """One seed's exploration actions for all its local envs (and its updated normaliser)."""
        c = self.config
        rng, noise_key, random_key, scale_key = jax.random.split(agent.rng, 4)
        noise_key, random_key, scale_key = map(_device_key, (noise_key, random_key, scale_key))
        obs = collect.env_state.obs
        normalizer = agent.normalizer
        if c.normalize_observations and not c.finetune_freeze_normalizer:
            normalizer = normalizer_update(normalizer, obs, axis_name=AXIS)
        policy_action = self.policy(agent.actor_params, normalizer, obs)
        unit = next_noise(
            collect.noise, noise_key, policy_action.shape, c.exploration_noise_correlation
        )
        noise = unit * collect.noise_scale[:, None]
        explore_action = jnp.clip(policy_action + noise, -1.0, 1.0)
        random_action = jax.random.uniform(random_key, policy_action.shape, minval=-1.0, maxval=1.0)
        action = jnp.where(random_phase, random_action, explore_action)
        kept = None if collect.noise is None else unit  # the process's state for the next step
        return agent.replace(normalizer=normalizer, rng=rng), action, scale_key, kept

    def _step_envs(self, env_state: State, action: jax.Array) -> State:
        """Every seed's local envs step as one flat batch: vmapping the batched env step over
        seeds instead would make JAX re-batch MJX's inner scans twice when tracing."""
        num_seeds = action.shape[0]
        total = num_seeds * self.local_envs

        def flat(x):
            return jnp.reshape(x, (total,) + x.shape[2:])

        def per_seed(x):
            return jnp.reshape(x, (num_seeds, self.local_envs) + x.shape[1:])

        nstate = BatchedAutoReset(self.env, total).step(
            jax.tree_util.tree_map(flat, env_state), flat(action)
        )
        return jax.tree_util.tree_map(per_seed, nstate)

    def _record(
        self, collect: CollectState, replay: ReplayState, action, nstate: State, scale_key, noise
    ):
        """One seed's transitions enter its local buffer; episode bookkeeping and metrics."""
        c = self.config
        obs = collect.env_state.obs
        done, invalid = nstate.done, nstate.info["invalid"]
        replay = replay_insert(replay, transition_of(obs, action, nstate), invalid < 0.5)

        episode_return = collect.episode_return + nstate.reward
        episode_length = collect.episode_length + 1
        finished = done * (1.0 - invalid)  # episodes that ended with valid physics

        def total(x):
            return jax.lax.psum(jnp.sum(x), AXIS)

        metrics = {
            "episodes": total(finished),
            "episode_return_sum": total(finished * episode_return),
            "episode_length_sum": total(finished * episode_length),
            "invalid_transitions": total(invalid),
        }
        for key, value in nstate.metrics.items():
            metrics[EPISODE_END_PREFIX + key] = total(finished * value)

        ended = done > 0.5
        fresh_scale = jax.random.uniform(
            scale_key,
            collect.noise_scale.shape,
            minval=c.exploration_noise_min,
            maxval=c.exploration_noise_max,
        )
        collect = CollectState(
            env_state=nstate,
            noise_scale=jnp.where(ended, fresh_scale, collect.noise_scale),
            episode_return=jnp.where(ended, 0.0, episode_return),
            episode_length=jnp.where(ended, 0, episode_length),
            noise=noise,  # a stationary process: it runs on across episodes
        )
        return collect, replay, metrics

    def update(
        self,
        agent: AgentState,
        batch: Transition,
        key: jax.Array,
        is_delay_step,
        actor_frozen=False,
    ):
        """One TD3 gradient update of one seed from a (device-local) batch of raw transitions.

        The critics always update; on every policy-delay step (``is_delay_step``) the target
        critics follow, and the actor (against the updated critics) and its target too unless
        ``actor_frozen`` (a fresh critic's warm-up). Gradients are averaged over the device axis.
        """
        c = self.config
        target_key = _device_key(key)
        obs, next_obs = batch.obs, batch.next_obs
        if c.normalize_observations:
            obs = normalize(agent.normalizer, obs, c.normalizer_clip)
            next_obs = normalize(agent.normalizer, next_obs, c.normalizer_clip)
        target = td3_target(
            self.networks,
            agent.target_actor_params,
            agent.target_critic_params,
            batch.reward,
            batch.discount,
            next_obs,
            target_key,
            gamma=c.gamma,
            target_noise=c.target_noise,
            target_noise_clip=c.target_noise_clip,
            reward_scale=c.reward_scale,
        )
        (c_loss, q_mean), grads = jax.value_and_grad(critic_loss, has_aux=True)(
            agent.critic_params, self.networks, obs, batch.action, target
        )
        grads, c_loss, q_mean = jax.lax.pmean((grads, c_loss, q_mean), AXIS)
        updates, critic_opt_state = self.critic_optimizer.update(
            grads, agent.critic_opt_state, agent.critic_params
        )
        critic_params = optax.apply_updates(agent.critic_params, updates)

        def actor_step(operands):
            actor_params, actor_opt_state, target_actor = operands
            a_loss, a_grads = jax.value_and_grad(actor_loss)(
                actor_params, critic_params, self.networks, obs, batch.action, c.bc_alpha
            )
            a_grads, a_loss = jax.lax.pmean((a_grads, a_loss), AXIS)
            a_updates, actor_opt_state = self.actor_optimizer.update(
                a_grads, actor_opt_state, actor_params
            )
            actor_params = optax.apply_updates(actor_params, a_updates)
            target_actor = polyak_update(target_actor, actor_params, c.tau)
            return (actor_params, actor_opt_state, target_actor), a_loss

        def keep(operands):
            return operands, jnp.zeros((), jnp.float32)

        actor_updated = jnp.logical_and(is_delay_step, jnp.logical_not(actor_frozen))
        (actor_params, actor_opt_state, target_actor), a_loss = jax.lax.cond(
            actor_updated,
            actor_step,
            keep,
            (agent.actor_params, agent.actor_opt_state, agent.target_actor_params),
        )
        target_critic = jax.lax.cond(
            is_delay_step,
            lambda t: polyak_update(t, critic_params, c.tau),
            lambda t: t,
            agent.target_critic_params,
        )
        agent = agent.replace(
            actor_params=actor_params,
            critic_params=critic_params,
            target_actor_params=target_actor,
            target_critic_params=target_critic,
            actor_opt_state=actor_opt_state,
            critic_opt_state=critic_opt_state,
        )
        metrics = {
            "critic_loss": c_loss,
            "q_mean": q_mean,
            "actor_loss": a_loss,
            "actor_updated": actor_updated.astype(jnp.float32),
        }
        return agent, metrics

    def _sample_and_update(
        self, agent: AgentState, replay: ReplayState, is_delay_step, actor_frozen
    ):
        rng, sample_key, target_key = jax.random.split(agent.rng, 3)
        batch = replay_sample(replay, _device_key(sample_key), self.local_batch)
        agent, metrics = self.update(
            agent.replace(rng=rng), batch, target_key, is_delay_step, actor_frozen
        )
        return agent, metrics

    def _train_step(self, state: TrainingState, _):
        cfg = self.config
        counters = state.counters
        random_phase = counters.train_steps < counters.random_action_train_steps
        # All local envs of every seed act once; transitions enter each seed's local buffer.
        agent, action, scale_key, noise = jax.vmap(self._act, in_axes=(0, 0, None))(
            state.agent, state.collect, random_phase
        )
        nstate = self._step_envs(state.collect.env_state, action)
        collect, replay, collect_metrics = jax.vmap(self._record)(
            state.collect, state.replay, action, nstate, scale_key, noise
        )
        buffer_train_steps = counters.buffer_train_steps + 1
        learning = buffer_train_steps >= self.warmup_train_steps
        num_seeds = jax.tree_util.tree_leaves(agent.rng)[0].shape[0]

        def run_updates(agent):
            def one(agent, i):
                is_delay_step = (counters.update_steps + i + 1) % cfg.policy_delay == 0
                actor_frozen = counters.train_steps < counters.actor_frozen_train_steps
                return jax.vmap(self._sample_and_update, in_axes=(0, 0, None, None))(
                    agent, replay, is_delay_step, actor_frozen
                )

            agent, metrics = jax.lax.scan(one, agent, jnp.arange(cfg.updates_per_step))
            return agent, {
                "critic_loss_sum": jnp.sum(metrics["critic_loss"], axis=0),
                "q_mean_sum": jnp.sum(metrics["q_mean"], axis=0),
                "actor_loss_sum": jnp.sum(metrics["actor_loss"], axis=0),
                "actor_updates": jnp.sum(metrics["actor_updated"], axis=0),
            }

        def no_updates(agent):
            zeros = jnp.zeros((num_seeds,), jnp.float32)
            return agent, {
                "critic_loss_sum": zeros,
                "q_mean_sum": zeros,
                "actor_loss_sum": zeros,
                "actor_updates": zeros,
            }

        agent, update_metrics = jax.lax.cond(learning, run_updates, no_updates, agent)
        updates_done = jnp.where(learning, cfg.updates_per_step, 0).astype(jnp.int32)
        counters = counters.replace(
            train_steps=counters.train_steps + 1,
            update_steps=counters.update_steps + updates_done,
            buffer_train_steps=buffer_train_steps,
        )
        metrics = {**collect_metrics, **update_metrics}
        metrics["critic_updates"] = jnp.broadcast_to(updates_done.astype(jnp.float32), (num_seeds,))
        metrics["params_finite"] = jax.vmap(ckpt.all_finite)(agent)
        state = TrainingState(counters=counters, agent=agent, collect=collect, replay=replay)
        return state, metrics

    # ----- compiled entry points ----------------------------------------------------------

    def _local_epoch(self, state: TrainingState, length: int):
        # Replay pointers carry a device axis; locally it has size 1: drop it for the step code.
        replay = state.replay
        state = state.replace(
            replay=replay.replace(position=replay.position[:, 0], size=replay.size[:, 0])
        )
        state, metrics = jax.lax.scan(self._train_step, state, None, length=length)
        replay = state.replay
        state = state.replace(
            replay=replay.replace(position=replay.position[:, None], size=replay.size[:, None])
        )
        return state, metrics

    def epoch_fn(self, length: int):
        """The jitted ``(state) -> (state, per-step metrics)`` for ``length`` training steps."""
        if length not in self._epoch_jits:
            sharded = jax.shard_map(
                functools.partial(self._local_epoch, length=length),
                mesh=self.mesh,
                in_specs=(self.specs,),
                out_specs=(self.specs, P(None, MEMBERS) if self.member_shards > 1 else P()),
                check_vma=False,
            )
            self._epoch_jits[length] = jax.jit(sharded, donate_argnums=0)
        return self._epoch_jits[length]

    def compile_epoch(self, state: TrainingState, length: int):
        key = _epoch_key(state, length)
        if key not in self._compiled_epochs:
            pending = self._pending_epochs.pop(key, None)
            compiled = None if pending is None else ahead.take(pending, f"the {length}-step epoch")
            if compiled is None:
                compiled = self.epoch_fn(length).lower(state).compile()
            self._compiled_epochs[key] = compiled
        return self._compiled_epochs[key]

    def compile_epoch_in_background(self, state: TrainingState, length: int) -> None:
        """Start compiling the ``length``-step program in a thread (`td3.ahead`).

        A budget that is not a whole number of epochs ends on a shorter epoch, a program of its
        own: about 40 s to compile on a GPU host, which the run would otherwise
        wait for at its end while the GPU idles. ``compile_epoch`` then takes the finished
        program, or compiles it itself if the thread failed. Only the state's shapes, dtypes,
        weak types and shardings are used.
        """
        key = _epoch_key(state, length)
        if key in self._compiled_epochs or key in self._pending_epochs:
            return
        shapes = jax.tree_util.tree_map(
            lambda x: jax.ShapeDtypeStruct(
                x.shape,
                x.dtype,
                sharding=getattr(x, "sharding", None),
                weak_type=getattr(getattr(x, "aval", None), "weak_type", False),
            ),
            state,
        )
        jitted = self.epoch_fn(length)  # created here, in the caller's thread
        self._pending_epochs[key] = ahead.compile_in_background(
            lambda: jitted.lower(shapes).compile(), "compile-epoch"
        )

    def update_fn(self):
        """Jitted ``update`` for one agent (no seed axis) with the batch sharded over the devices:
        the gradient-averaging path on its own, for tests and benchmarks."""
        sharded = jax.shard_map(
            self.update,
            mesh=self.mesh,
            in_specs=(P(), P(AXIS), P(), P()),
            out_specs=P(),
            check_vma=False,
        )
        return jax.jit(sharded)

    def evaluate_fn(self, env: Env, num_episodes: int, with_trajectory: bool = False):
        """Jitted ``(actor_params, normalizer, keys, env_params) -> metrics`` for every member
        (leading axis) at once."""
        key = (id(env), num_episodes, with_trajectory)
        if key not in self._evals:
            agents = functools.partial(
                evaluate_agents,
                env,
                self.policy,
                num_episodes=num_episodes,
                with_trajectory=with_trajectory,
            )
            self._evals[key] = (env, jax.jit(agents))
        return self._evals[key][1]


def transition_of(obs: jax.Array, action: jax.Array, nstate: State) -> Transition:
    """The replay transition of a step from ``obs`` by ``action`` to ``nstate``: it bootstraps
    through a time-limit end (``truncated``), not through a terminal one."""
    terminated = nstate.done * (1.0 - nstate.info["truncated"])
    return Transition(
        obs=obs,
        action=action,
        reward=nstate.reward,
        next_obs=nstate.info["final_obs"],
        discount=1.0 - terminated,
    )


def _epoch_key(state, length: int) -> tuple:
    """The cache key of the ``length``-step epoch program for states shaped like ``state``."""
    return (length, ahead.tree_signature(state))


def _seed_keys(seeds: Sequence[int]) -> jax.Array:
    return jnp.stack([jax.random.PRNGKey(s) for s in seeds])


def _check_divisible(num_envs: int, config: TD3Config, num_devices: int) -> None:
    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    if num_envs % num_devices:
        raise ValueError(
            f"num_envs ({num_envs}) must be a multiple of the number of devices ({num_devices})"
        )
    if config.batch_size % num_devices:
        raise ValueError(
            f"TD3Config.batch_size ({config.batch_size}) must be a multiple of the number of devices ({num_devices})"
        )
    if config.buffer_size // num_devices < num_envs // num_devices:
        raise ValueError(
            f"TD3Config.buffer_size ({config.buffer_size}) gives {config.buffer_size // num_devices} slots per device, "
            f"fewer than the {num_envs // num_devices} envs each device inserts per step"
        )


def _mesh(devices: Sequence[jax.Device], member_shards: int) -> Mesh:
    """1-D over the env axis; 2-D (member groups x env axis) with member_shards > 1. Devices come
    process by process (jax.devices()), so a member group spans consecutive processes' devices."""
    if member_shards == 1:
        return Mesh(np.asarray(devices), (AXIS,))
    return Mesh(np.asarray(devices).reshape(member_shards, -1), (MEMBERS, AXIS))


def get_program(
    env: Env, config: TD3Config, num_envs: int, devices: tuple, member_shards: int = 1
) -> TD3Program:
    return _cached_program(env, program_config(config), num_envs, tuple(devices), member_shards)


@functools.lru_cache(maxsize=8)
def _cached_program(
    env: Env, config: TD3Config, num_envs: int, devices: tuple, member_shards: int
) -> TD3Program:
    return TD3Program(env, config, num_envs, devices, member_shards)
