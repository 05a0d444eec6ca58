"""The TD3 training program: one compiled step, epochs as ``lax.scan``, seeds vmapped,
envs and batches sharded over local devices.

One training step: every env acts once (uniform random actions during the warm-up, else the
actor plus per-env Gaussian noise), the transitions enter the replay buffer (invalid ones
dropped), then ``updates_per_step`` gradient updates run. Clipped double-Q, target policy
smoothing and the delayed actor/target update follow Fujimoto et al. (2018).

Layout of the state (``TrainingState``), and why:

- ``counters``: scalars shared by all seeds and devices. All seeds step in lockstep, so keeping
  them outside the seed ``vmap`` lets the warm-up and policy-delay branches stay real
  ``lax.cond``s (a batched predicate would turn them into selects that compute both sides).
- ``agent``: per seed, replicated over devices (params, targets, optimiser states, normaliser,
  rng). Gradients and normaliser statistics are averaged/summed over devices, so replicas stay
  identical.
- ``collect`` and ``replay``: per seed, sharded over devices along the env / buffer axis. Each
  device inserts its own envs' transitions into its own slice of the buffer and samples
  ``batch_size / num_devices`` from it; the replay pointers carry one entry per device.

Device-local randomness is the replicated key folded with the device index, so a run on one
device draws the same numbers for device 0 as a run with more devices.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import json
import math
import os
import time
import warnings
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from pghrl_jax.envs.base import Env, State
from pghrl_jax.envs.wrappers import BatchedAutoReset
from pghrl_jax.td3 import checkpoint as ckpt
from pghrl_jax.td3.config import HOST_ONLY_FIELDS, TD3Config, program_config
from pghrl_jax.td3.errors import TrainingDiverged
from pghrl_jax.td3.evaluate import PER_EPISODE_SUFFIX, TRAJECTORY_PREFIX, evaluate_agents, make_policy
from pghrl_jax.td3.losses import actor_loss, critic_loss, td3_target
from pghrl_jax.td3.networks import TD3Networks, make_networks
from pghrl_jax.td3.normalizer import NormalizerState, normalize, normalizer_init, normalizer_refit_misfits, normalizer_reweight, normalizer_update
from pghrl_jax.td3.replay import ReplayState, Transition, replay_init, replay_insert, replay_sample, transition_spec

AXIS = "data"
EVAL_STREAM = 0xE7A1  # folded into a seed's key to derive its evaluation keys
EPISODE_END_PREFIX = "episode_end/"
REQUIRED_INFO_KEYS = ("truncated", "invalid", "rng")


@struct.dataclass
class Counters:
    train_steps: jax.Array  # int32: training steps taken (each = num_envs env steps per seed)
    update_steps: jax.Array  # int32: critic updates taken
    buffer_train_steps: jax.Array  # int32: training steps since this replay buffer started filling
    random_action_train_steps: jax.Array  # int32: steps [0, this) act uniformly at random
    actor_frozen_train_steps: jax.Array  # int32: steps [0, this) update the critic only


@struct.dataclass
class AgentState:
    actor_params: Any
    critic_params: Any
    target_actor_params: Any
    target_critic_params: Any
    actor_opt_state: Any
    critic_opt_state: Any
    normalizer: NormalizerState
    rng: jax.Array


@struct.dataclass
class CollectState:
    env_state: State  # batched over envs, post-reset (see BatchedAutoReset)
    noise_scale: jax.Array  # (num_envs,) exploration std of each env's current episode
    episode_return: jax.Array  # (num_envs,) return so far in each env's current episode
    episode_length: jax.Array  # (num_envs,) int32


@struct.dataclass
class TrainingState:
    counters: Counters
    agent: AgentState  # leading seed axis
    collect: CollectState  # (seed, env, ...)
    replay: ReplayState  # (seed, capacity, ...); position/size (seed, device)


@dataclasses.dataclass
class TrainResult:
    """Final parameters per seed (leading seed axis), the metric history and the final state."""

    policy_params: Any
    critic_params: Any
    normalizer: NormalizerState
    history: list[dict[str, Any]]
    seeds: tuple[int, ...]
    env_steps: int
    config: TD3Config
    state: TrainingState
    final_eval: dict[str, np.ndarray] | None
    # Calls whose epochs led to this state: this one if it trained, and those whose checkpoints it
    # resumed from (a call killed before its first checkpoint left nothing and is not counted).
    # wall_seconds is the training wall (compiles included; start-up, restoring and the caller's
    # work not) of all those calls, each up to its last checkpoint, this one to its end, and
    # compile_seconds their waiting for compiles, counted the same way; the prior_ fields are the
    # earlier calls' part (0 for a fresh run).
    compile_seconds: float = 0.0
    training_calls: int = 1
    wall_seconds: float = 0.0
    prior_wall_seconds: float = 0.0
    prior_compile_seconds: float = 0.0


def polyak_update(target, online, tau: float):
    """target <- tau * online + (1 - tau) * target, leaf by leaf."""
    return jax.tree_util.tree_map(lambda t, o: (1.0 - tau) * t + tau * o, target, online)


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

    def __init__(self, env: Env, config: TD3Config, num_envs: int, devices: Sequence[jax.Device]):
        num_devices = len(devices)
        _check_divisible(num_envs, config, num_devices)
        self.env = env
        self.config = config
        self.num_envs = num_envs
        self.num_devices = num_devices
        self.local_envs = num_envs // num_devices
        self.local_batch = config.batch_size // num_devices
        self.local_capacity = config.buffer_size // num_devices
        self.random_action_train_steps = math.ceil(config.learning_starts / num_envs)
        self.warmup_train_steps = max(1, math.ceil(config.learning_starts / num_envs))
        self.mesh = Mesh(np.asarray(devices), (AXIS,))
        self.networks: TD3Networks = make_networks(config, env.observation_size, env.action_size)
        self.policy = make_policy(self.networks, config)
        self.actor_optimizer = make_optimizer(config.actor_learning_rate, config)
        self.critic_optimizer = make_optimizer(config.critic_learning_rate, config)
        abstract = self._state_shapes(1)
        self._check_env_state(abstract.collect.env_state)
        self.specs = self._state_specs(abstract)
        self.shardings = jax.tree_util.tree_map(
            lambda spec: NamedSharding(self.mesh, spec), self.specs, is_leaf=lambda x: isinstance(x, P)
        )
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

    def _init_seed(self, seed_key: jax.Array):
        agent_key, env_key, scale_key = jax.random.split(seed_key, 3)
        c = self.config
        env_state = BatchedAutoReset(self.env, self.num_envs).reset(env_key)
        collect = CollectState(
            env_state=env_state,
            noise_scale=jax.random.uniform(
                scale_key, (self.num_envs,), minval=c.exploration_noise_min, maxval=c.exploration_noise_max
            ),
            episode_return=jnp.zeros((self.num_envs,), jnp.float32),
            episode_length=jnp.zeros((self.num_envs,), jnp.int32),
        )
        return self._init_agent(agent_key), collect, self._empty_replay()

    def _empty_replay(self) -> ReplayState:
        example = transition_spec(self.env.observation_size, self.env.action_size)
        replay = replay_init(self.local_capacity * self.num_devices, example)
        pointer = jnp.zeros((self.num_devices,), jnp.int32)
        return replay.replace(position=pointer, size=pointer)

    def _init_state(self, seed_keys: jax.Array, random_action_train_steps: jax.Array,
                    actor_frozen_train_steps: jax.Array) -> TrainingState:
        agent, collect, replay = jax.vmap(self._init_seed)(seed_keys)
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
        return jax.eval_shape(self._init_state, jnp.zeros((num_seeds, 2), jnp.uint32), counter, counter)

    def init(self, seeds: Sequence[int], *, random_warmup: bool = True, critic_warmup_env_steps: int = 0) -> TrainingState:
        """Fresh state. ``random_warmup``: uniform random actions until learning starts (off when
        fine-tuning: the inherited policy fills the buffer). ``critic_warmup_env_steps`` > 0: the
        actor stays frozen for that many env steps after learning starts (a fresh critic)."""
        random_steps = self.random_action_train_steps if random_warmup else 0
        # Updates start at step warmup_train_steps - 1 (see _train_step's ``learning``).
        frozen = self.warmup_train_steps - 1 + math.ceil(critic_warmup_env_steps / self.num_envs) if critic_warmup_env_steps else 0
        return self._init_jit(_seed_keys(seeds), jnp.asarray(random_steps, jnp.int32), jnp.asarray(frozen, jnp.int32))

    def empty_replay(self, num_seeds: int) -> ReplayState:
        fn = jax.jit(
            lambda: jax.vmap(lambda _: self._empty_replay())(jnp.arange(num_seeds)),
            out_shardings=self.shardings.replay,
        )
        return fn()

    def abstract_state(self, num_seeds: int) -> TrainingState:
        """ShapeDtypeStructs with shardings, the restore target for checkpoints."""
        shapes = self._state_shapes(num_seeds)
        return jax.tree_util.tree_map(
            lambda a, s: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=s), shapes, self.shardings
        )

    def place(self, tree, shardings):
        return jax.tree_util.tree_map(jax.device_put, tree, shardings)

    def _state_specs(self, abstract: TrainingState) -> TrainingState:
        def everywhere(tree):
            return jax.tree_util.tree_map(lambda _: P(), tree)

        def split(tree):
            return jax.tree_util.tree_map(lambda _: P(None, AXIS), tree)

        return TrainingState(
            counters=everywhere(abstract.counters),
            agent=everywhere(abstract.agent),
            collect=split(abstract.collect),
            replay=split(abstract.replay),
        )

    def _check_env_state(self, env_state: State) -> None:
        name = type(self.env).__name__
        missing = [k for k in REQUIRED_INFO_KEYS if k not in env_state.info]
        if missing:
            raise KeyError(f"{name}.reset must put info keys {missing} (see pghrl_jax/envs/base.py)")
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
        noise = jax.random.normal(noise_key, policy_action.shape) * collect.noise_scale[:, None]
        explore_action = jnp.clip(policy_action + noise, -1.0, 1.0)
        random_action = jax.random.uniform(random_key, policy_action.shape, minval=-1.0, maxval=1.0)
        action = jnp.where(random_phase, random_action, explore_action)
        return agent.replace(normalizer=normalizer, rng=rng), action, scale_key

    def _step_envs(self, env_state: State, action: jax.Array) -> State:
        """Every seed's local envs step as one flat batch: vmapping the batched env step over
        seeds instead would make JAX re-batch MJX's inner scans twice when tracing."""
        num_seeds = action.shape[0]
        total = num_seeds * self.local_envs

        def flat(x):
            return jnp.reshape(x, (total,) + x.shape[2:])

        def per_seed(x):
            return jnp.reshape(x, (num_seeds, self.local_envs) + x.shape[1:])

        nstate = BatchedAutoReset(self.env, total).step(jax.tree_util.tree_map(flat, env_state), flat(action))
        return jax.tree_util.tree_map(per_seed, nstate)

    def _record(self, collect: CollectState, replay: ReplayState, action, nstate: State, scale_key):
        """One seed's transitions enter its local buffer; episode bookkeeping and metrics."""
        c = self.config
        obs = collect.env_state.obs
        done, truncated, invalid = nstate.done, nstate.info["truncated"], nstate.info["invalid"]
        terminated = done * (1.0 - truncated)
        transition = Transition(
            obs=obs,
            action=action,
            reward=nstate.reward,
            next_obs=nstate.info["final_obs"],
            discount=1.0 - terminated,
        )
        replay = replay_insert(replay, transition, invalid < 0.5)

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
            scale_key, collect.noise_scale.shape, minval=c.exploration_noise_min, maxval=c.exploration_noise_max
        )
        collect = CollectState(
            env_state=nstate,
            noise_scale=jnp.where(ended, fresh_scale, collect.noise_scale),
            episode_return=jnp.where(ended, 0.0, episode_return),
            episode_length=jnp.where(ended, 0, episode_length),
        )
        return collect, replay, metrics

    def update(self, agent: AgentState, batch: Transition, key: jax.Array, is_delay_step, actor_frozen=False):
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
        updates, critic_opt_state = self.critic_optimizer.update(grads, agent.critic_opt_state, agent.critic_params)
        critic_params = optax.apply_updates(agent.critic_params, updates)

        def actor_step(operands):
            actor_params, actor_opt_state, target_actor = operands
            a_loss, a_grads = jax.value_and_grad(actor_loss)(actor_params, critic_params, self.networks, obs,
                                                             batch.action, c.bc_alpha)
            a_grads, a_loss = jax.lax.pmean((a_grads, a_loss), AXIS)
            a_updates, actor_opt_state = self.actor_optimizer.update(a_grads, actor_opt_state, actor_params)
            actor_params = optax.apply_updates(actor_params, a_updates)
            target_actor = polyak_update(target_actor, actor_params, c.tau)
            return (actor_params, actor_opt_state, target_actor), a_loss

        def keep(operands):
            return operands, jnp.zeros((), jnp.float32)

        actor_updated = jnp.logical_and(is_delay_step, jnp.logical_not(actor_frozen))
        (actor_params, actor_opt_state, target_actor), a_loss = jax.lax.cond(
            actor_updated, actor_step, keep, (agent.actor_params, agent.actor_opt_state, agent.target_actor_params)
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

    def _sample_and_update(self, agent: AgentState, replay: ReplayState, is_delay_step, actor_frozen):
        rng, sample_key, target_key = jax.random.split(agent.rng, 3)
        batch = replay_sample(replay, _device_key(sample_key), self.local_batch)
        agent, metrics = self.update(agent.replace(rng=rng), batch, target_key, is_delay_step, actor_frozen)
        return agent, metrics

    def _train_step(self, state: TrainingState, _):
        cfg = self.config
        counters = state.counters
        random_phase = counters.train_steps < counters.random_action_train_steps
        # All local envs of every seed act once; transitions enter each seed's local buffer.
        agent, action, scale_key = jax.vmap(self._act, in_axes=(0, 0, None))(state.agent, state.collect, random_phase)
        nstate = self._step_envs(state.collect.env_state, action)
        collect, replay, collect_metrics = jax.vmap(self._record)(state.collect, state.replay, action, nstate, scale_key)
        buffer_train_steps = counters.buffer_train_steps + 1
        learning = buffer_train_steps >= self.warmup_train_steps
        num_seeds = jax.tree_util.tree_leaves(agent.rng)[0].shape[0]

        def run_updates(agent):
            def one(agent, i):
                is_delay_step = (counters.update_steps + i + 1) % cfg.policy_delay == 0
                actor_frozen = counters.train_steps < counters.actor_frozen_train_steps
                return jax.vmap(self._sample_and_update, in_axes=(0, 0, None, None))(
                    agent, replay, is_delay_step, actor_frozen)

            agent, metrics = jax.lax.scan(one, agent, jnp.arange(cfg.updates_per_step))
            return agent, {
                "critic_loss_sum": jnp.sum(metrics["critic_loss"], axis=0),
                "q_mean_sum": jnp.sum(metrics["q_mean"], axis=0),
                "actor_loss_sum": jnp.sum(metrics["actor_loss"], axis=0),
                "actor_updates": jnp.sum(metrics["actor_updated"], axis=0),
            }

        def no_updates(agent):
            zeros = jnp.zeros((num_seeds,), jnp.float32)
            return agent, {"critic_loss_sum": zeros, "q_mean_sum": zeros, "actor_loss_sum": zeros, "actor_updates": zeros}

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
        state = state.replace(replay=replay.replace(position=replay.position[:, 0], size=replay.size[:, 0]))
        state, metrics = jax.lax.scan(self._train_step, state, None, length=length)
        replay = state.replay
        state = state.replace(replay=replay.replace(position=replay.position[:, None], size=replay.size[:, None]))
        return state, metrics

    def epoch_fn(self, length: int):
        """The jitted ``(state) -> (state, per-step metrics)`` for ``length`` training steps."""
        if length not in self._epoch_jits:
            sharded = jax.shard_map(
                functools.partial(self._local_epoch, length=length),
                mesh=self.mesh,
                in_specs=(self.specs,),
                out_specs=(self.specs, P()),
                check_vma=False,
            )
            self._epoch_jits[length] = jax.jit(sharded, donate_argnums=0)
        return self._epoch_jits[length]

    def compile_epoch(self, state: TrainingState, length: int):
        key = _epoch_key(state, length)
        if key not in self._compiled_epochs:
            pending = self._pending_epochs.pop(key, None)
            compiled = None
            if pending is not None:
                try:
                    compiled = pending.result()
                except Exception as error:  # the run goes on: compile here, as without the thread
                    warnings.warn(f"background compile of the {length}-step epoch failed ({error!r}); "
                                  "compiling it now", RuntimeWarning, stacklevel=2)
            if compiled is None:
                compiled = self.epoch_fn(length).lower(state).compile()
            self._compiled_epochs[key] = compiled
        return self._compiled_epochs[key]

    def compile_epoch_in_background(self, state: TrainingState, length: int) -> None:
        """Start compiling the ``length``-step program in a thread (XLA's compile releases the GIL).

        A budget that is not a whole number of epochs ends on a shorter epoch, a program of its
        own: about 40 s to compile on the GPU host (session 8), which the run would otherwise
        wait for at its end while the GPU idles. ``compile_epoch`` then takes the finished
        program, or compiles it itself if the thread failed. Only the state's shapes, dtypes,
        weak types and shardings are used. The thread does not see the caller's thread-local JAX
        contexts (``with jax.default_matmul_precision(...)``): this code sets precision per layer
        and through the environment, never by context.
        """
        key = _epoch_key(state, length)
        if key in self._compiled_epochs or key in self._pending_epochs:
            return
        shapes = jax.tree_util.tree_map(
            lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=getattr(x, "sharding", None),
                                           weak_type=getattr(getattr(x, "aval", None), "weak_type", False)), state)
        jitted = self.epoch_fn(length)  # created here, in the caller's thread
        pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="compile-epoch")
        self._pending_epochs[key] = pool.submit(lambda: jitted.lower(shapes).compile())
        pool.shutdown(wait=False)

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
        """Jitted ``(actor_params, normalizer, keys) -> metrics`` for every seed (leading axis) at once."""
        key = (id(env), num_episodes, with_trajectory)
        if key not in self._evals:
            agents = functools.partial(
                evaluate_agents, env, self.policy, num_episodes=num_episodes, with_trajectory=with_trajectory
            )
            self._evals[key] = (env, jax.jit(agents))
        return self._evals[key][1]


def _tree_signature(tree) -> tuple:
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    return (treedef, tuple((x.shape, str(x.dtype)) for x in leaves))


def _epoch_key(state, length: int) -> tuple:
    """The cache key of the ``length``-step epoch program for states shaped like ``state``."""
    return (length, _tree_signature(state))


def _seed_keys(seeds: Sequence[int]) -> jax.Array:
    return jnp.stack([jax.random.PRNGKey(s) for s in seeds])


def _check_divisible(num_envs: int, config: TD3Config, num_devices: int) -> None:
    if num_envs < 1:
        raise ValueError(f"num_envs must be >= 1, got {num_envs}")
    if num_envs % num_devices:
        raise ValueError(f"num_envs ({num_envs}) must be a multiple of the number of devices ({num_devices})")
    if config.batch_size % num_devices:
        raise ValueError(
            f"TD3Config.batch_size ({config.batch_size}) must be a multiple of the number of devices ({num_devices})"
        )
    if config.buffer_size // num_devices < num_envs // num_devices:
        raise ValueError(
            f"TD3Config.buffer_size ({config.buffer_size}) gives {config.buffer_size // num_devices} slots per device, "
            f"fewer than the {num_envs // num_devices} envs each device inserts per step"
        )


def get_program(env: Env, config: TD3Config, num_envs: int, devices: tuple) -> TD3Program:
    return _cached_program(env, program_config(config), num_envs, tuple(devices))


@functools.lru_cache(maxsize=8)
def _cached_program(env: Env, config: TD3Config, num_envs: int, devices: tuple) -> TD3Program:
    return TD3Program(env, config, num_envs, devices)


# ----- the host loop ----------------------------------------------------------------------


def _drop_rows_after(metrics_path: str, env_steps: int) -> None:
    """Forget curve rows logged after the state training continues from (a run killed after its
    last checkpoint logged them; the resumed run logs those env steps again)."""
    if not os.path.exists(metrics_path):
        return
    with open(metrics_path) as f:
        lines = [l for l in f if l.strip()]
    keep = [l for l in lines if json.loads(l).get("env_steps", 0) <= env_steps]
    if len(keep) != len(lines):
        tmp = f"{metrics_path}.tmp"
        with open(tmp, "w") as f:
            f.writelines(keep)
        os.replace(tmp, metrics_path)


def _crossed(previous: int, current: int, every: int | None) -> bool:
    return every is not None and current // every > previous // every


def _finite_or_none(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _summarize_epoch(metrics: dict[str, np.ndarray], seed_index: int) -> dict[str, Any]:
    """Per-seed record of one epoch from the per-step metrics (shape (steps, seeds))."""
    m = {k: v[:, seed_index] for k, v in metrics.items()}
    critic_updates = float(m["critic_updates"].sum())
    actor_updates = float(m["actor_updates"].sum())
    episodes = float(m["episodes"].sum())

    def ratio(num: float, den: float) -> float | None:
        return _finite_or_none(num / den) if den > 0 else None

    record = {
        "critic_loss": ratio(float(m["critic_loss_sum"].sum()), critic_updates),
        "q_mean": ratio(float(m["q_mean_sum"].sum()), critic_updates),
        "actor_loss": ratio(float(m["actor_loss_sum"].sum()), actor_updates),
        "critic_updates": int(critic_updates),
        "actor_updates": int(actor_updates),
        "invalid_transitions": int(m["invalid_transitions"].sum()),
        "train/episodes": int(episodes),
        "train/episode_return": ratio(float(m["episode_return_sum"].sum()), episodes),
        "train/episode_length": ratio(float(m["episode_length_sum"].sum()), episodes),
    }
    for key, values in m.items():
        if key.startswith(EPISODE_END_PREFIX):
            record["train/" + key[len(EPISODE_END_PREFIX):]] = ratio(float(values.sum()), episodes)
    return record


def _eval_summary(results: dict[str, np.ndarray], seed_index: int) -> dict[str, Any]:
    return {
        "eval/" + k: _finite_or_none(v[seed_index])
        for k, v in results.items()
        if not k.endswith(PER_EPISODE_SUFFIX) and not k.startswith(TRAJECTORY_PREFIX)
    }


def _eval_keys(seeds: Sequence[int], env_steps: int) -> jax.Array:
    return jnp.stack(
        [jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(s), EVAL_STREAM), env_steps) for s in seeds]
    )


def _run_info(env: Env, num_envs: int, seeds: Sequence[int], num_devices: int) -> dict[str, Any]:
    return {
        "env": type(env).__name__,
        "observation_size": env.observation_size,
        "action_size": env.action_size,
        "num_envs": num_envs,
        "seeds": list(seeds),
        "num_devices": num_devices,
    }


ARCHITECTURE_FIELDS = ("actor_hidden_sizes", "critic_hidden_sizes", "layer_norm", "num_critics", "normalize_observations")


def _load_finetune_agent(program: TD3Program, init_from: str, num_seeds: int):
    """Actor/critic params, targets and normaliser from the latest checkpoint in ``init_from``."""
    source_config = ckpt.read_config(init_from)
    source_run = ckpt.read_run_info(init_from)
    mismatched = [
        f for f in ARCHITECTURE_FIELDS if getattr(source_config, f) != getattr(program.config, f)
    ]
    if mismatched:
        raise ValueError(
            f"init_from={init_from!r} was trained with a different network/normaliser: "
            + ", ".join(f"{f}={getattr(source_config, f)!r} (now {getattr(program.config, f)!r})" for f in mismatched)
        )
    for field in ("observation_size", "action_size"):
        if source_run[field] != getattr(program.env, field):
            raise ValueError(
                f"init_from={init_from!r} has {field}={source_run[field]}, the env has {getattr(program.env, field)}"
            )
    source_seeds = len(source_run["seeds"])
    _check_source_seeds(init_from, source_seeds, num_seeds)
    store = ckpt.CheckpointStore(init_from, keep=source_config.keep_checkpoints)
    step = store.latest_step()
    if step is None:
        raise FileNotFoundError(f"init_from={init_from!r} holds no complete checkpoint")
    abstract_agent = program.abstract_state(source_seeds).agent
    agent = store.restore(step, {"agent": abstract_agent})["agent"]
    store.close()
    return _per_seed(agent, num_seeds)


def _finetune_normalizer(normalizer: NormalizerState, config: TD3Config, first_obs: jax.Array) -> NormalizerState:
    """The source run's normaliser (one per seed), as the config asks: its misfit features refitted
    on the new env's first observations ``first_obs`` (seed, env, obs), then re-weighted."""
    if config.finetune_refit_rms is not None:
        normalizer = jax.vmap(lambda n, o: normalizer_refit_misfits(n, o, config.finetune_refit_rms))(normalizer, first_obs)
    if config.finetune_normalizer_count is not None:
        normalizer = jax.vmap(lambda n: normalizer_reweight(n, config.finetune_normalizer_count))(normalizer)
    return normalizer


def _epoch_env_steps(config: TD3Config, eval_every_env_steps: int | None, checkpointing: bool) -> int:
    """Env steps per compiled epoch: the log interval, or the evaluation or (when checkpointing)
    checkpoint interval where that is shorter. Why: both happen only between epochs, so an epoch
    longer than their interval would skip some of them without a word (an evaluation every 16k env
    steps under the gpu preset's 262k log interval came only at the end)."""
    checkpoint_every = config.checkpoint_every_env_steps if checkpointing else None
    return min(i for i in (config.log_every_env_steps, eval_every_env_steps, checkpoint_every) if i)


def _check_source_seeds(init_from: str, source_seeds: int, num_seeds: int) -> None:
    if source_seeds not in (1, num_seeds):
        raise ValueError(
            f"init_from={init_from!r} holds {source_seeds} seeds; fine-tuning needs 1 (broadcast) or {num_seeds}"
        )


def _per_seed(tree, num_seeds: int):
    """``tree`` (leading seed axis of 1 or ``num_seeds``) with ``num_seeds`` seeds: one source
    seed starts every seed."""
    if jax.tree_util.tree_leaves(tree)[0].shape[0] == num_seeds:
        return tree
    return jax.tree_util.tree_map(lambda x: jnp.repeat(x, num_seeds, axis=0), tree)


def _load_finetune_policy(program: TD3Program, path: str, num_seeds: int):
    """Actors and normalisers from a policy file (``checkpoint.save_policy``), one per seed."""
    abstract = program.abstract_state(1).agent
    actor, normalizer = ckpt.load_policy(path, abstract.actor_params, abstract.normalizer)
    _check_source_seeds(path, jax.tree_util.tree_leaves(actor)[0].shape[0], num_seeds)
    return _per_seed((actor, normalizer), num_seeds)


def train(
    env: Env,
    config: TD3Config,
    *,
    num_envs: int,
    total_env_steps: int,
    seed: int = 0,
    num_seeds: int = 1,
    eval_env: Env | None = None,
    eval_every_env_steps: int | None = None,
    eval_episodes: int = 16,
    checkpoint_dir: str | None = None,
    resume: bool = False,
    init_from: str | None = None,
    metrics_path: str | None = None,
    progress: bool = False,
    progress_fn: Callable[[int, dict[str, Any]], None] | None = None,
    devices: Sequence[jax.Device] | None = None,
    max_wall_seconds: float | None = None,
) -> TrainResult:
    """Train ``num_seeds`` TD3 agents (seeds ``seed .. seed+num_seeds-1``) in one program.

    ``total_env_steps`` is per seed, rounded up to whole training steps of ``num_envs``.
    Evaluation (on ``eval_env``, or ``env`` when None) runs when the env-step count crosses a
    multiple of ``eval_every_env_steps`` and at the end; checkpoints likewise with
    ``config.checkpoint_every_env_steps`` and at the end. ``resume`` continues from the latest
    complete checkpoint in ``checkpoint_dir`` when there is one (else starts fresh);
    ``max_wall_seconds`` ends training at the epoch boundary after which the next epoch, at the
    last epoch's pace, would end past that many seconds of this call's training loop (counted
    after start-up and restoring; then saves and evaluates as at the end; the first epoch always
    runs). A caller's hard time limit must cover the cap plus start-up, the final save and
    evaluation, and any last-epoch compile the cap could not foresee. ``init_from`` starts from
    another run's params and normaliser with a fresh buffer and optimiser and no random-action
    warm-up (the policy fills the buffer during the warm-up; ignored when ``resume`` finds a
    checkpoint): a checkpoint directory gives actors, critics and
    targets; a policy file (``checkpoint.save_policy``) gives actors and normalisers only, and the
    fresh critics then learn alone for ``config.critic_warmup_env_steps`` before the actors move.
    """
    if total_env_steps < 1:
        raise ValueError(f"total_env_steps must be >= 1, got {total_env_steps}")
    if config.finetune_freeze_normalizer and init_from is None:
        raise ValueError("finetune_freeze_normalizer keeps an inherited normaliser fixed: it needs init_from "
                         "(a run from scratch would never normalise)")
    if num_seeds < 1:
        raise ValueError(f"num_seeds must be >= 1, got {num_seeds}")
    if eval_every_env_steps is not None and eval_every_env_steps < 1:
        raise ValueError(f"eval_every_env_steps must be None or >= 1, got {eval_every_env_steps}")
    if eval_episodes < 1:
        raise ValueError(f"eval_episodes must be >= 1, got {eval_episodes}")
    if resume and checkpoint_dir is None:
        raise ValueError("resume=True needs a checkpoint_dir")
    devices = tuple(jax.local_devices() if devices is None else devices)
    seeds = tuple(seed + i for i in range(num_seeds))
    program = get_program(env, config, num_envs, devices)
    eval_env = env if eval_env is None else eval_env
    if (eval_env.observation_size, eval_env.action_size) != (env.observation_size, env.action_size):
        raise ValueError("eval_env must have the same observation and action sizes as env")
    evaluating = eval_every_env_steps is not None

    store = None
    state = None
    prior = _Prior()
    run_info = _run_info(env, num_envs, seeds, len(devices))
    if checkpoint_dir is not None:
        store = ckpt.CheckpointStore(checkpoint_dir, keep=config.keep_checkpoints)
        latest = store.latest_step()
        if latest is not None:
            if not resume:
                raise FileExistsError(
                    f"{checkpoint_dir} already holds checkpoints (latest at env step {latest}); "
                    "pass resume=True to continue it or use an empty directory"
                )
            state, prior = _restore_for_resume(program, store, latest, config, run_info)
            ckpt.write_config(store.directory, config)  # host-only fields may have changed
    if state is None:
        if init_from is not None and os.path.isfile(init_from):
            actor, normalizer = _load_finetune_policy(program, init_from, num_seeds)
            state = program.init(seeds, random_warmup=False, critic_warmup_env_steps=config.critic_warmup_env_steps)
            # The target starts as a copy (a separate buffer: the epoch donates every state buffer).
            target_actor = jax.tree_util.tree_map(jnp.copy, actor)
            agent = state.agent.replace(actor_params=actor, target_actor_params=target_actor,
                                        normalizer=_finetune_normalizer(normalizer, config, state.collect.env_state.obs))
            state = state.replace(agent=program.place(agent, program.shardings.agent))
        elif init_from is not None:
            loaded = _load_finetune_agent(program, init_from, num_seeds)
            state = program.init(seeds, random_warmup=False)
            agent = state.agent.replace(
                actor_params=loaded.actor_params,
                critic_params=loaded.critic_params,
                target_actor_params=loaded.target_actor_params,
                target_critic_params=loaded.target_critic_params,
                normalizer=_finetune_normalizer(loaded.normalizer, config, state.collect.env_state.obs),
            )
            state = state.replace(agent=program.place(agent, program.shardings.agent))
        else:
            state = program.init(seeds)
        if store is not None:
            ckpt.write_config(store.directory, config)
            ckpt.write_run_info(store.directory, run_info)

    train_steps = int(state.counters.train_steps)
    total_train_steps = math.ceil(total_env_steps / num_envs)
    steps_per_epoch = max(1, math.ceil(_epoch_env_steps(config, eval_every_env_steps, store is not None) / num_envs))
    history: list[dict[str, Any]] = []
    final_eval = None
    compile_seconds = 0.0
    epochs_run = 0
    start_wall = _now()
    last_saved = train_steps if store is not None and store.latest_step() == train_steps * num_envs else None
    last_eval_results = None
    last_eval_at = None
    bar = _progress_bar(progress, total_train_steps * num_envs, train_steps * num_envs)
    if metrics_path is not None:
        _drop_rows_after(metrics_path, train_steps * num_envs)
    metrics_file = open(metrics_path, "a") if metrics_path is not None else None
    # A shorter last epoch is a program of its own: compiled while the epochs run (started after
    # the first one, not beside the first program's compile), not at the end.
    remainder = (total_train_steps - train_steps) % steps_per_epoch
    last_epoch_pending = bool(remainder) and total_train_steps - train_steps > steps_per_epoch
    seconds_per_step = 0.0  # the last epoch's pace

    def passes_cap(steps: int) -> bool:
        """Whether ``steps`` more training steps at the last epoch's pace would end past the cap."""
        return max_wall_seconds is not None and _now() - start_wall + steps * seconds_per_step > max_wall_seconds

    def next_epoch_passes_cap() -> bool:
        next_length = min(steps_per_epoch, total_train_steps - train_steps)
        return next_length > 0 and passes_cap(next_length)

    try:
        while train_steps < total_train_steps:
            length = min(steps_per_epoch, total_train_steps - train_steps)
            t0 = _now()
            epoch = program.compile_epoch(state, length)
            t1 = _now()
            compile_seconds += t1 - t0
            state, metrics = epoch(state)
            metrics = jax.device_get(metrics)
            t2 = _now()
            previous_env_steps = train_steps * num_envs
            train_steps += length
            env_steps = train_steps * num_envs
            _raise_if_diverged(metrics, seeds, train_steps - length, num_envs, store)
            seconds_per_step = (t2 - t1) / length
            if last_epoch_pending:
                # Not for a run the wall-clock cap will stop first (by this epoch's pace): it
                # would never use the program, and its compile would outlive the run.
                if not passes_cap(total_train_steps - train_steps):
                    program.compile_epoch_in_background(state, remainder)
                last_epoch_pending = False

            if next_epoch_passes_cap():
                # The next epoch would end past the wall-clock budget: end here as if this were
                # the last epoch (final checkpoint and evaluation included); resumable later.
                total_train_steps = train_steps
            final = train_steps == total_train_steps
            eval_results = None
            if evaluating and (final or _crossed(previous_env_steps, env_steps, eval_every_env_steps)):
                eval_fn = program.evaluate_fn(eval_env, eval_episodes)
                eval_results = jax.device_get(
                    eval_fn(state.agent.actor_params, state.agent.normalizer, _eval_keys(seeds, env_steps))
                )
                last_eval_results, last_eval_at = eval_results, env_steps
            if store is not None and (final or _crossed(previous_env_steps, env_steps, config.checkpoint_every_env_steps)):
                _save(store, state, config, env_steps, prior, _now() - start_wall, compile_seconds)
                last_saved = train_steps
            if not final and next_epoch_passes_cap():
                # This boundary's periodic evaluation or checkpoint used the time: end here (the
                # final checkpoint and evaluation below are only made where these were not).
                total_train_steps = train_steps
            epochs_run += 1

            wall = prior.wall_seconds + _now() - start_wall
            sps = length * num_envs / max(t2 - t1, 1e-9)
            gradient_steps = int(state.counters.update_steps)
            records = []
            for i, s in enumerate(seeds):
                record = {
                    "env_steps": env_steps,
                    "seed": s,
                    "seed_index": i,
                    "wall_seconds": wall,
                    "training_call": prior.training_calls + 1,  # 1 + the calls before (resumes)
                    "sps": sps,
                    "sps_all_seeds": sps * num_seeds,
                    "gradient_steps": gradient_steps,
                    **_summarize_epoch(metrics, i),
                }
                if eval_results is not None:
                    record.update(_eval_summary(eval_results, i))
                records.append(record)
            history.extend(records)
            if metrics_file is not None:
                for record in records:
                    metrics_file.write(json.dumps(record, allow_nan=False) + "\n")
                metrics_file.flush()
            summary = _mean_over_seeds(records)
            if progress_fn is not None:
                progress_fn(env_steps, summary)
            _update_bar(bar, length * num_envs, summary, config.success_metric)
        if store is not None and last_saved != train_steps:
            _save(store, state, config, train_steps * num_envs, prior, _now() - start_wall, compile_seconds)
        if evaluating:
            if last_eval_at == train_steps * num_envs:
                final_eval = last_eval_results
            else:
                eval_fn = program.evaluate_fn(eval_env, eval_episodes)
                final_eval = jax.device_get(
                    eval_fn(state.agent.actor_params, state.agent.normalizer, _eval_keys(seeds, train_steps * num_envs))
                )
    finally:
        if metrics_file is not None:
            metrics_file.close()
        if bar is not None:
            bar.close()
        if store is not None:
            store.close()
    wall_seconds = _now() - start_wall

    return TrainResult(
        policy_params=state.agent.actor_params,
        critic_params=state.agent.critic_params,
        normalizer=state.agent.normalizer,
        history=history,
        seeds=seeds,
        env_steps=train_steps * num_envs,
        config=config,
        state=state,
        final_eval=final_eval,
        compile_seconds=prior.compile_seconds + compile_seconds,
        training_calls=prior.training_calls + (1 if epochs_run else 0),
        wall_seconds=prior.wall_seconds + wall_seconds,
        prior_wall_seconds=prior.wall_seconds,
        prior_compile_seconds=prior.compile_seconds,
    )


def _now() -> float:
    """The training loop's clock (a function of its own so that tests can drive it)."""
    return time.perf_counter()


def _restore_for_resume(program: TD3Program, store, step: int, config: TD3Config, run_info: dict):
    saved_config = ckpt.read_config(store.directory)
    diff = {
        f.name: (getattr(saved_config, f.name), getattr(config, f.name))
        for f in dataclasses.fields(TD3Config)
        if getattr(saved_config, f.name) != getattr(config, f.name) and f.name not in HOST_ONLY_FIELDS
    }
    if diff:
        raise ValueError(f"cannot resume {store.directory}: TD3Config differs (saved, now): {diff}")
    saved_run = ckpt.read_run_info(store.directory)
    if saved_run != run_info:
        diff = {k: (saved_run.get(k), run_info.get(k)) for k in set(saved_run) | set(run_info) if saved_run.get(k) != run_info.get(k)}
        raise ValueError(f"cannot resume {store.directory}: run settings differ (saved, now): {diff}")
    abstract = program.abstract_state(len(run_info["seeds"]))
    items = {name: getattr(abstract, name) for name in ckpt.STATE_ITEMS}
    if saved_config.save_replay:
        items[ckpt.REPLAY_ITEM] = abstract.replay
    items[ckpt.META_ITEM] = None
    restored = store.restore(step, items)
    counters = restored["counters"]
    if saved_config.save_replay:
        replay = restored[ckpt.REPLAY_ITEM]
    else:
        # No buffer saved: start a fresh one and wait for it to refill before updating again.
        replay = program.empty_replay(len(run_info["seeds"]))
        counters = program.place(counters.replace(buffer_train_steps=jnp.zeros((), jnp.int32)), program.shardings.counters)
    state = TrainingState(counters=counters, agent=restored["agent"], collect=restored["collect"], replay=replay)
    meta = restored[ckpt.META_ITEM]
    # Checkpoints written before the call count was kept were written by at least one call.
    prior = _Prior(training_calls=int(meta.get("training_calls", 1)), wall_seconds=float(meta["wall_seconds"]),
                   compile_seconds=float(meta.get("compile_seconds", 0.0)))
    return state, prior


@dataclasses.dataclass(frozen=True)
class _Prior:
    """What the calls before this one did, read from the checkpoint it resumes from: a killed call
    writes no summary of its own, so its checkpoints carry the count and the seconds."""

    training_calls: int = 0
    wall_seconds: float = 0.0
    compile_seconds: float = 0.0


def _save(store, state: TrainingState, config: TD3Config, env_steps: int, prior: _Prior,
          wall_seconds: float, compile_seconds: float) -> None:
    meta = {"env_steps": env_steps, "train_steps": int(state.counters.train_steps),
            "wall_seconds": prior.wall_seconds + wall_seconds,
            "compile_seconds": prior.compile_seconds + compile_seconds,
            "training_calls": prior.training_calls + 1}
    store.save(env_steps, state, save_replay=config.save_replay, meta=meta)


def _raise_if_diverged(metrics, seeds, first_train_step: int, num_envs: int, store) -> None:
    finite = np.asarray(metrics["params_finite"])  # (steps, seeds)
    if finite.all():
        return
    step_index, seed_index = np.argwhere(~finite)[0]
    env_step = (first_train_step + int(step_index) + 1) * num_envs
    last_good = store.latest_step() if store is not None else None
    where = f"; last good checkpoint: env step {last_good} in {store.directory}" if store is not None else ""
    raise TrainingDiverged(
        f"non-finite parameters after env step {env_step} (training step {first_train_step + int(step_index) + 1}, "
        f"seed {seeds[seed_index]}){where}"
    )


def _mean_over_seeds(records: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in records[0]:
        if key in ("seed", "seed_index"):
            continue
        values = [r[key] for r in records if isinstance(r.get(key), (int, float))]
        if values:
            out[key] = float(np.mean(values))
    return out


def _progress_bar(enabled: bool, total: int, initial: int):
    if not enabled:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, unit="env-step", unit_scale=True, dynamic_ncols=True)


def _update_bar(bar, advance: int, summary: dict[str, Any], success_metric: str) -> None:
    if bar is None:
        return
    postfix = {"sps": f"{summary.get('sps', float('nan')):.0f}"}
    if summary.get("train/episode_return") is not None:
        postfix["return"] = f"{summary['train/episode_return']:.3g}"
    key = "eval/" + success_metric
    if key in summary:
        postfix[success_metric] = f"{summary[key]:.3f}"
    bar.set_postfix(postfix, refresh=False)
    bar.update(advance)
