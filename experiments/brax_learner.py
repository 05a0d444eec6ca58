"""Brax's PPO and SAC as the sweep's learners: ``python -m experiments.sweep --learner brax_ppo``
(or ``brax_sac``; the default is ``td3``), with ``BraxSettings`` (``--brax FIELD=VALUE``).

``train_brax`` is the call ``experiments.training`` makes in place of ``td3.train``: for every
cell (variant) and seed, Brax's ``ppo.train`` / ``sac.train`` on ``BraxEnv(env,
variant_params(variant))`` with ``wrap_env_fn=wrap_for_training`` (``pghrl_jax.brax_env``); each
trained policy is converted into this project's actor params and ``NormalizerState``
(``convert_policy``), the seeds stacked on the leading axis, in a ``BraxResult`` holding the
``td3.TrainResult`` fields the sweep reads. The final evaluation (``td3.evaluate``), the physics
checks (held-out physics, MuJoCo's C engine), the cell's files and ``report``, ``compare`` and
``play`` then treat the cell as a TD3 cell.

**The policy network is this project's actor.** Brax's ``FeedForwardNetwork`` around
``PolicyMLP``: the TD3 config's ``actor_hidden_sizes``, relu, its ``layer_norm`` and
``matmul_precision``, layers named and initialised as Brax's policy MLP names and initialises
them (``hidden_<i>``, ``LayerNorm_<i>``, lecun_uniform). Its output is Brax's tanh-normal
parameters (``2 x action_size``: the mean, then the scale); the deterministic action is the tanh
of the mean, and the converted actor keeps that half of the last layer. Where Brax's own MLP
(``brax.training.networks.MLP``, as ``make_ppo_networks`` / ``make_sac_networks`` build it)
differs, and why it is not used as it is: it applies LayerNorm after the activation (Dense,
relu, LayerNorm) where this project's actor applies it before (Dense, LayerNorm, relu);
``make_ppo_networks`` gives the policy no LayerNorm at all and defaults to swish;
``make_sac_networks`` gives policy and Q networks one hidden-size list; and no Brax MLP takes a
matmul precision (JAX's default precision applies). Without LayerNorm, PolicyMLP computes what
Brax's MLP computes (tested). The value network (PPO) and Q networks (SAC) are Brax's own, relu,
of ``BraxSettings.critic_hidden_sizes`` (None: the TD3 config's), SAC's with the TD3 config's
``layer_norm`` in Brax's order.

**The normaliser is exact.** Observations are normalised where the TD3 config normalises them
(``normalize_observations``). Brax keeps its running statistics (Welford: count, mean, summed
variance, ``running_statistics.update``), but the networks read them through this project's
rule (``td3.normalizer.normalize``: std = sqrt(variance + 1e-8), clipped at ``normalizer_clip``)
instead of Brax's (std = sqrt(variance), at least 1e-6, no clip), so the converted
NormalizerState (count, mean, m2 = the summed variance) gives the actor the inputs Brax's
policy saw, to float32 rounding, also beyond the clip. Against stock Brax normalisation this
differs only in features whose std is below 1e-4 and in normalised values beyond
``normalizer_clip`` std. Brax updates the statistics with every observation of its rollouts
(PPO before each training step's updates, SAC at every actor step).

**Metrics rows** (``<cell>/metrics.jsonl``, the keys TD3's rows have where Brax has the value),
one per seed at the end of every Brax epoch (``num_evals``: one per ``--log-every-env-steps``,
or ``--eval-every-env-steps``, by default): ``env_steps``, ``seed``, ``seed_index``, ``group``,
``wall_seconds`` (since this seed's Brax call began), ``training_call`` (1), ``sps`` and
``sps_all_seeds`` (equal: seeds train one after the other), ``gradient_steps``; the losses
(PPO's ``total_loss``, ``policy_loss``, ``v_loss``, ``entropy_loss``; SAC's ``critic_loss``,
``actor_loss``, ``alpha_loss`` and ``buffer_size``); and the episodes of Brax's evaluator, run
then on ``--eval-episodes`` fresh episodes of the training env: ``train/episode_return``,
``train/episode_length`` and ``train/<metric>`` for every env metric at its episode's last step
(the adapter's ``end_`` metrics: ``train/success``, ``train/lifted``, ...), with the policy's
sampled actions as in training; with ``--eval-every-env-steps`` the same as ``eval/`` keys with
deterministic actions. Brax's training-episode logger (``log_training_metrics``) is not used: its
host callback keeps JAX from caching the compiled training program, which then compiles anew
(twice) for every seed.

What a Brax cell does not do: resume (Brax keeps no checkpoints here: a capped cell trains
again from the start), fine-tune (relocate and align, refused for now), stop on a plateau
(its seeds train in calls of their own), run under jax.distributed. The wall-clock cap
(``--max-train-seconds``, PPO only: SAC hands out no params between epochs) is shared out over
the seeds and cells of the call, each stopping at the end of the Brax epoch after which its
next epoch, at its last epoch's pace (the first includes Brax's compile), would pass its share;
done.json then records each seed's env steps and the cell's ``env_steps`` is their minimum.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import flax.linen as linen
import jax
import jax.numpy as jnp
import numpy as np

from experiments.common import log
from experiments.config import SweepConfig
from pghrl_jax.td3.normalizer import VARIANCE_EPSILON, NormalizerState, normalize
from pghrl_jax.td3.train import stack_group_params

# Brax's losses, as its progress_fn names them after "training/" (PPO's, then SAC's).
LOSSES = ("total_loss", "policy_loss", "v_loss", "entropy_loss")
LOSSES += ("critic_loss", "actor_loss", "alpha_loss")


# ----------------------------------------------------------------- networks


class PolicyMLP(linen.Module):
    """This project's actor MLP (``td3.networks.MLP``: Dense, [LayerNorm], relu per hidden layer)
    with Brax's layer names and kernel initialiser; ``output_size`` is Brax's distribution
    parameter count (2 x action_size)."""

    hidden_sizes: Sequence[int]
    output_size: int
    layer_norm: bool = False
    precision: str = "highest"

    @linen.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        precision = jax.lax.Precision[self.precision.upper()]
        init = jax.nn.initializers.lecun_uniform()
        for i, size in enumerate(self.hidden_sizes):
            x = linen.Dense(size, name=f"hidden_{i}", kernel_init=init, precision=precision)(x)
            if self.layer_norm:
                x = linen.LayerNorm()(x)  # LayerNorm_<i>, as this project's actor names it
            x = linen.relu(x)
        last = f"hidden_{len(self.hidden_sizes)}"
        return linen.Dense(self.output_size, name=last, kernel_init=init, precision=precision)(x)


def normalizer_state(stats) -> NormalizerState:
    """Brax's running statistics (``RunningStatisticsState``, Welford mode) as this project's
    NormalizerState: the same count (Brax's 64-bit count as float32, as Brax divides by it),
    mean, and m2 = the summed variance (at least 0, as Brax clamps it)."""
    count = stats.count
    if hasattr(count, "hi"):  # brax.training.types.UInt64
        count = jnp.asarray(count.hi).astype(jnp.float32) * jnp.float32(2.0**32) + jnp.asarray(
            count.lo
        ).astype(jnp.float32)
    return NormalizerState(
        count=jnp.asarray(count, jnp.float32),
        mean=jnp.asarray(stats.mean, jnp.float32),
        m2=jnp.maximum(jnp.asarray(stats.summed_variance, jnp.float32), 0.0),
    )


def preprocess_fn(td3) -> Callable:
    """The networks' ``preprocess_observations_fn``: this project's normalisation of the TD3
    config (from Brax's statistics), or none."""
    if not td3.normalize_observations:
        return lambda obs, stats: obs
    return lambda obs, stats: normalize(normalizer_state(stats), obs, td3.normalizer_clip)


def network_factory(learner: str, td3, settings) -> Callable:
    """Brax's ``network_factory`` for ``learner``: PPONetworks or SACNetworks whose policy is
    this project's actor (module docstring). Brax's ``preprocess_observations_fn`` (its own
    normalisation, or none) is replaced by ``preprocess_fn(td3)``: Brax's ``normalize_observations``
    is the TD3 config's, so the two agree on whether to normalise."""
    from brax.training import distribution
    from brax.training import networks as brax_networks

    critic_sizes = tuple(settings.critic_hidden_sizes or td3.critic_hidden_sizes)

    def make(observation_size, action_size: int, preprocess_observations_fn=None):
        obs_size = int(jax.tree_util.tree_leaves(observation_size)[-1])
        preprocess = preprocess_fn(td3)
        dist = distribution.NormalTanhDistribution(event_size=action_size)
        module = PolicyMLP(
            tuple(td3.actor_hidden_sizes), dist.param_size, td3.layer_norm, td3.matmul_precision
        )
        dummy = jnp.zeros((1, obs_size))
        policy = brax_networks.FeedForwardNetwork(
            init=lambda key: module.init(key, dummy),
            apply=lambda stats, params, obs: module.apply(params, preprocess(obs, stats)),
        )
        if learner == "brax_ppo":
            from brax.training.agents.ppo import networks as ppo_networks

            value = brax_networks.make_value_network(
                obs_size,
                preprocess_observations_fn=preprocess,
                hidden_layer_sizes=critic_sizes,
                activation=linen.relu,
            )
            return ppo_networks.PPONetworks(
                policy_network=policy, value_network=value, parametric_action_distribution=dist
            )
        from brax.training.agents.sac import networks as sac_networks

        q = brax_networks.make_q_network(
            obs_size,
            action_size,
            preprocess_observations_fn=preprocess,
            hidden_layer_sizes=critic_sizes,
            activation=linen.relu,
            layer_norm=td3.layer_norm,
        )
        return sac_networks.SACNetworks(
            policy_network=policy, q_network=q, parametric_action_distribution=dist
        )

    return make


def convert_policy(policy_params, normalizer_params, action_size: int):
    """A Brax policy (PolicyMLP's params, Brax's running statistics) as this project's actor
    params (``td3.networks.Actor``) and NormalizerState: ``hidden_<i>`` -> ``Dense_<i>``,
    ``LayerNorm_<i>`` kept, the last layer cut to the mean's ``action_size`` outputs."""
    layers = policy_params["params"]
    dense = sorted(
        (k for k in layers if k.startswith("hidden_")), key=lambda k: int(k.split("_")[1])
    )
    mlp = {}
    for i, name in enumerate(dense):
        layer = {k: jnp.asarray(v) for k, v in layers[name].items()}
        if i == len(dense) - 1:
            layer = {
                "kernel": layer["kernel"][:, :action_size],
                "bias": layer["bias"][:action_size],
            }
        mlp[f"Dense_{i}"] = layer
    for name, value in layers.items():
        if name.startswith("LayerNorm_"):
            mlp[name] = {k: jnp.asarray(v) for k, v in value.items()}
    return {"params": {"MLP_0": mlp}}, normalizer_state(normalizer_params)


# ----------------------------------------------------------------- what a call trains


@dataclasses.dataclass
class BraxResult:
    """The ``td3.TrainResult`` fields the sweep reads (final evaluation, physics checks,
    ``write_cell``), and each cell's Brax record for its done.json (``cell_records``)."""

    policy_params: Any  # this project's actor params, leading member axis
    normalizer: NormalizerState  # leading member axis
    env_params: Any  # each member's variant params, leading member axis
    seeds: tuple[int, ...]
    group_slices: tuple[tuple[int, int], ...]
    history: list[dict[str, Any]]
    env_steps: int  # the fewest any member ran
    stopped_early: bool = False  # no plateau stop for Brax learners
    wall_seconds: float = 0.0  # the Brax calls of every cell, compiles and evaluations included
    compile_seconds: float | None = None  # Brax compiles inside its calls: not measured apart
    training_calls: int = 1
    cell_records: dict[str, dict[str, Any]] = dataclasses.field(default_factory=dict)


def epochs(total_steps: int, wanted: int) -> tuple[int, int]:
    """(epochs, steps per epoch) for ``total_steps`` training steps in about ``wanted`` epochs
    of equal length, running at most one epoch's steps past ``total_steps`` (Brax runs whole
    epochs of whole training steps)."""
    per = math.ceil(total_steps / max(1, min(wanted, total_steps)))
    return math.ceil(total_steps / per), per


def brax_plan(config: SweepConfig, task: str) -> dict[str, Any]:
    """The epochs a Brax call of ``task`` runs: ``num_evals`` (Brax's count: epochs + 1, an
    evaluation before the first epoch and after each; 1: one epoch, no evaluation before it), the
    env steps it reaches per seed, and what a training step is."""
    settings, td3 = config.brax(), config.td3()
    budget = config.budget(task)
    every = config.eval_every_env_steps or td3.log_every_env_steps
    if config.learner == "brax_ppo":
        step, prefill = settings.ppo_env_steps_per_training_step(), 0
    else:
        step = config.num_envs
        prefill = math.ceil(settings.min_replay_size / config.num_envs) * config.num_envs
    steps = math.ceil((budget - prefill) / step)
    if settings.num_evals is None:
        count, per = epochs(steps, math.ceil(budget / every))
        num_evals = count + 1 if count > 1 else 1  # 1 and 2 both run one epoch, 2 evaluates first
    else:  # Brax's own rounding
        num_evals = settings.num_evals
        count = max(num_evals - 1, 1)
        per = math.ceil((budget - prefill) / (count * step))
    return {
        "num_evals": num_evals,
        "epochs": count,
        "training_steps_per_epoch": per,
        "env_steps_per_training_step": step,
        "prefill_env_steps": prefill,
        "env_steps": prefill + count * per * step,
    }


def train_kwargs(config: SweepConfig, task: str, env_episode_length: int) -> dict[str, Any]:
    """The plain arguments of ``ppo.train`` / ``sac.train`` for ``task`` (the seed, env,
    networks and callbacks are added per call): what done.json records as ``brax``."""
    settings, td3 = config.brax(), config.td3()
    evaluating = bool(config.eval_every_env_steps)  # else the evaluator samples its actions
    common = dict(
        num_timesteps=config.budget(task),
        episode_length=env_episode_length,
        num_envs=config.num_envs,
        learning_rate=settings.learning_rate,
        discounting=settings.discounting,
        reward_scaling=settings.reward_scaling,
        normalize_observations=td3.normalize_observations,
        num_evals=brax_plan(config, task)["num_evals"],
        num_eval_envs=config.eval_episodes,
        deterministic_eval=evaluating,
        batch_size=settings.batch_size,
    )
    if config.learner == "brax_ppo":
        return dict(
            common,
            entropy_cost=settings.entropy_cost,
            unroll_length=settings.unroll_length,
            num_minibatches=settings.num_minibatches,
            num_updates_per_batch=settings.num_updates_per_batch,
            clipping_epsilon=settings.clipping_epsilon,
            gae_lambda=settings.gae_lambda,
            max_grad_norm=settings.max_grad_norm,
            run_evals=True,  # the metrics rows' episodes
        )
    return dict(
        common,
        grad_updates_per_step=settings.grad_updates_per_step,
        min_replay_size=settings.min_replay_size,
        max_replay_size=settings.max_replay_size,
        tau=settings.tau,
    )


def _finite(x) -> float | None:
    try:
        x = float(np.asarray(x))
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


class _CapReached(Exception):
    """Raised from Brax's progress_fn at an epoch end: this call's share of the cap is spent."""


LOG_SECONDS = 30.0  # at most one progress line per this many seconds of a Brax call


class _Run:
    """One Brax call's callbacks: its metrics rows, the watchdog's beat, the params Brax hands
    out at each epoch end (PPO's ``policy_params_fn``) and its share of the wall-clock cap."""

    def __init__(self, config: SweepConfig, plan: dict, member: dict, write, beat, cap, label=""):
        self.learner, self.settings = config.learner, config.brax()
        self.evaluating = bool(config.eval_every_env_steps)
        self.num_envs = config.num_envs
        self.plan, self.member, self.write, self.beat, self.cap = plan, member, write, beat, cap
        self.label = label  # "[task/variant] learner seed s": where the progress lines say
        self.start = self.last_epoch_end = self.last_log = time.time()
        self.params, self.step = None, 0

    def policy_params_fn(self, step, make_policy, params) -> None:
        self.params, self.step = params, int(step)

    def progress_fn(self, step: int, metrics: dict) -> None:
        """Brax's call at the end of an epoch (and before the first, with an evaluation)."""
        if self.beat is not None:
            self.beat()
        step = int(step)
        row = self._epoch_row(metrics)
        self._row(step, row)
        now = time.time()
        epoch, self.last_epoch_end = now - self.last_epoch_end, now
        if self.label and (
            step == 0 or step >= self.plan["env_steps"] or now - self.last_log >= LOG_SECONDS
        ):
            self._log_progress(step, row, now)
        if (
            self.cap is not None
            and 0 < step < self.plan["env_steps"]
            and now - self.start + epoch > self.cap
        ):
            raise _CapReached()

    def _log_progress(self, step: int, row: dict, now: float) -> None:
        """A line per LOG_SECONDS (and at the first and last epoch): Brax's compiled epochs
        give no other sign of life, and its first training epoch compiles for minutes."""
        self.last_log = now
        success = row.get("eval/success", row.get("train/success"))
        log(
            f"{self.label}: {step:,} of {self.plan['env_steps']:,} env steps at {now - self.start:.0f} s"
            + (f", success {success:.2f}" if success is not None else "")
            + ("; the first training epoch compiles now" if step == 0 else "")
        )

    def _gradient_steps(self, step: int) -> int:
        if self.learner == "brax_ppo":
            s = self.settings
            per = s.num_updates_per_batch * s.num_minibatches
            return step // self.plan["env_steps_per_training_step"] * per
        actor_steps = max(0, step - self.plan["prefill_env_steps"]) // self.num_envs
        return actor_steps * self.settings.grad_updates_per_step

    def _epoch_row(self, metrics: dict) -> dict:
        """The evaluator's episodes (``train/``: sampled actions; ``eval/``: deterministic),
        the losses and the pace."""
        prefix = "eval/" if self.evaluating else "train/"
        row = {}
        if "training/sps" in metrics:
            row["sps"] = row["sps_all_seeds"] = _finite(metrics["training/sps"])
        for key in LOSSES:
            if "training/" + key in metrics:
                row[key] = _finite(metrics["training/" + key])
        if "training/buffer_current_size" in metrics:
            row["buffer_size"] = _finite(metrics["training/buffer_current_size"])
        if "eval/avg_episode_length" in metrics:
            row[prefix + "episode_return"] = _finite(metrics.get("eval/episode_reward"))
            row[prefix + "episode_length"] = _finite(metrics["eval/avg_episode_length"])
            for key, value in metrics.items():
                if key.startswith("eval/episode_end_") and not key.endswith("_std"):
                    row[prefix + key.removeprefix("eval/episode_end_")] = _finite(value)
        return row

    def _row(self, step: int, row: dict) -> None:
        self.write(
            {
                "env_steps": step,
                **self.member,
                "wall_seconds": time.time() - self.start,
                "training_call": 1,
                "gradient_steps": self._gradient_steps(step),
                **row,
            }
        )


def train_brax(config: SweepConfig, task: str, env, groups, plans, *, records_fn=None, beat=None):
    """Every cell of ``groups`` (``td3.MemberGroup``: its seeds, variant params and metrics
    file) trained by Brax, one call per seed; a ``BraxResult``."""
    from brax.training.agents.ppo import train as ppo
    from brax.training.agents.sac import train as sac

    from pghrl_jax.brax_env import BraxEnv, wrap_for_training

    if jax.process_count() > 1:
        raise RuntimeError(f"--learner {config.learner} runs in one process (no jax.distributed)")
    train = ppo.train if config.learner == "brax_ppo" else sac.train
    td3 = config.td3()
    kwargs = train_kwargs(config, task, env.episode_length)
    plan = brax_plan(config, task)
    log(
        f"[{task}] {config.learner}: {plan['epochs']} epochs of {plan['training_steps_per_epoch']}"
        f" training steps ({plan['env_steps_per_training_step']:,} env steps each"
        + (
            f", after {plan['prefill_env_steps']:,} filling the buffer"
            if plan["prefill_env_steps"]
            else ""
        )
        + f"): {plan['env_steps']:,} env steps per seed for a budget of {config.budget(task):,}"
    )
    factory = network_factory(config.learner, td3, config.brax())
    runs = sum(len(g.seeds) for g in groups)
    history, actors, normalizers, slices, records = [], [], [], [], {}
    started, done_runs = time.time(), 0
    for gi, (group, cell_plan) in enumerate(zip(groups, plans)):
        adapter = BraxEnv(env, group.env_params)
        steps, seconds = [], []
        first = len(actors)
        with open(group.metrics_path, "w") as rows:  # a Brax cell always starts over

            def write(record, rows=rows):
                rows.write(json.dumps(record, allow_nan=False) + "\n")
                rows.flush()
                history.append(record)
                if records_fn is not None:
                    records_fn([record])

            for index, seed in enumerate(group.seeds):
                cap = None
                if config.max_train_seconds is not None:
                    left = config.max_train_seconds - (time.time() - started)
                    cap = max(0.0, left) / (runs - done_runs)
                member = {"seed": seed, "seed_index": index, "group": gi}
                label = f"[{task}/{cell_plan.variant}] {config.learner} seed {seed}"
                run = _Run(config, plan, member, write, beat, cap, label)
                extra = {"policy_params_fn": run.policy_params_fn} if train is ppo.train else {}
                t0 = time.time()
                try:
                    _, params, _ = train(
                        adapter,
                        wrap_env_fn=wrap_for_training,
                        network_factory=factory,
                        seed=seed,
                        progress_fn=run.progress_fn,
                        **kwargs,
                        **extra,
                    )
                    reached = plan["env_steps"]
                except _CapReached:
                    params, reached = run.params, run.step
                seconds.append(time.time() - t0)
                steps.append(reached)
                done_runs += 1
                actor, normalizer = convert_policy(params[1], params[0], env.action_size)
                actors.append(actor)
                normalizers.append(normalizer)
        slices.append((first, len(actors)))
        records[cell_plan.variant] = {
            "brax": dict(kwargs),
            "brax_epochs": plan,
            "brax_networks": {
                "policy": "this project's actor (experiments.brax_learner.PolicyMLP)",
                "actor_hidden_sizes": list(td3.actor_hidden_sizes),
                "layer_norm": td3.layer_norm,
                "critic_hidden_sizes": list(
                    config.brax().critic_hidden_sizes or td3.critic_hidden_sizes
                ),
            },
            "brax_normalizer": {
                "normalize_observations": td3.normalize_observations,
                "clip": td3.normalizer_clip,
                "variance_epsilon": VARIANCE_EPSILON,
                "rule": "Brax's running statistics, this project's normalize() (in Brax's "
                "networks too)",
            },
            "env_steps_per_seed": steps,
            "train_seconds_per_seed": seconds,
        }
    stack = lambda trees: jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *trees)  # noqa: E731
    all_steps = [s for r in records.values() for s in r["env_steps_per_seed"]]
    return BraxResult(
        policy_params=stack(actors),
        normalizer=stack(normalizers),
        env_params=stack_group_params(env, groups),  # as TD3's training stacks them
        seeds=tuple(s for g in groups for s in g.seeds),
        group_slices=tuple(slices),
        history=history,
        env_steps=min(all_steps),
        wall_seconds=time.time() - started,
        cell_records=records,
    )
