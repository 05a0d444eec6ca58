"""The sweep's configuration: one frozen dataclass, its presets, and command-line overrides.

The resolved config (with the TD3 and env configs it implies) is printed at the start of every
run and saved as `config.json` in the results folder, so every number can be traced to it.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import math
import os
from typing import Any

from experiments import validate
from experiments.common import CELL, POLICY_FILE
from experiments.watchdog import DEFAULT_STALL_SECONDS, check_stall_seconds
from pghrl_jax.envs.config import TASKS, EnvConfig
from pghrl_jax.rewards import VARIANTS, RewardConfig
from pghrl_jax.td3.config import PRESETS as TD3_PRESETS
from pghrl_jax.td3.config import TD3Config, td3_preset

# The training cube's side [m] (the scene's, EnvConfig.cube_side): size 0% of every evaluation.
TRAINING_SIDE = EnvConfig().cube_side
# EnvConfig fields the sweep sets itself, which --env cannot: what sets them instead.
ENV_FIELDS_SET_HERE = {"task": "set by --tasks", "episode_length": "set by --episode-length"}
# TD3Config fields that are SweepConfig fields too (one way to set each: the sweep's field, given,
# replaces the TD3 preset's value; None keeps it), which --td3 cannot: what sets them instead.
TD3_FIELDS_SET_HERE = {
    "log_every_env_steps": "set by --log-every-env-steps",
    "checkpoint_every_env_steps": "set by --checkpoint-every-env-steps",
}


def _flag(field: str) -> str:
    return "--" + field.replace("_", "-")


# Who trains a cell: this project's TD3 (experiments.training), or Brax's PPO or SAC on the same
# env through pghrl_jax.brax_env (experiments.brax_learner). A cell's files are the same.
LEARNERS = ("td3", "brax_ppo", "brax_sac")
# BraxSettings fields the sweep sets itself, which --brax cannot: what sets them instead.
BRAX_FIELDS_SET_HERE = {
    "num_timesteps": "set by --env-steps (the lift budget per seed)",
    "num_envs": "set by --num-envs",
    "episode_length": "set by --episode-length",
    "seed": "set by --first-seed and --seeds",
    "num_eval_envs": "set by --eval-episodes",
    "normalize_observations": "set by --td3 normalize_observations (the actor's inputs)",
}


@dataclasses.dataclass(frozen=True)
class BraxSettings:
    """Brax's PPO and SAC hyper-parameters of a ``--learner brax_ppo`` / ``brax_sac`` sweep, set
    with ``--brax FIELD=VALUE``. Defaults: MuJoCo Playground's PPO config of its Panda pick-cube
    task (``PandaPickCube``: learning rate, entropy cost, discount, unroll length, batch size,
    minibatches, updates per batch, reward scaling) and, for SAC's own fields, Playground's DM
    Control Suite SAC config. The networks are the TD3 config's (``actor_hidden_sizes``,
    ``layer_norm``, ``critic_hidden_sizes`` unless given here), so that a trained policy is this
    project's actor (experiments.brax_learner)."""

    learning_rate: float = 1e-3
    discounting: float = 0.97  # Playground's pick-cube PPO (its SAC: 0.99)
    reward_scaling: float = 1.0
    # Brax's epochs per training call minus one (its progress_fn, evaluations and, here, the
    # wall-clock cap act between epochs). None: one epoch per --eval-every-env-steps, else per
    # --log-every-env-steps (the TD3 preset's log interval where the sweep sets none).
    num_evals: int | None = None
    # PPO's value network and SAC's Q networks; None: the TD3 config's critic_hidden_sizes.
    critic_hidden_sizes: tuple[int, ...] | None = None
    # PPO: env steps per training step = batch_size x num_minibatches x unroll_length.
    batch_size: int = 512  # PPO: unrolls per minibatch; SAC: transitions per gradient step
    entropy_cost: float = 2e-2
    unroll_length: int = 10
    num_minibatches: int = 32
    num_updates_per_batch: int = 8
    clipping_epsilon: float = 0.3  # Brax's default
    gae_lambda: float = 0.95  # Brax's default
    max_grad_norm: float | None = None
    # SAC.
    grad_updates_per_step: int = 8
    min_replay_size: int = 8192
    max_replay_size: int = 4_194_304
    tau: float = 0.005  # Brax's default

    def __post_init__(self):
        if isinstance(self.critic_hidden_sizes, list):
            object.__setattr__(self, "critic_hidden_sizes", tuple(self.critic_hidden_sizes))
        for name in (
            "batch_size",
            "unroll_length",
            "num_minibatches",
            "num_updates_per_batch",
            "grad_updates_per_step",
            "max_replay_size",
        ):
            validate.count(getattr(self, name), f"--brax {name}")
        validate.integer(self.min_replay_size, "--brax min_replay_size", 0)
        if self.num_evals is not None:
            validate.count(self.num_evals, "--brax num_evals")
        for name in ("learning_rate", "reward_scaling", "clipping_epsilon"):
            validate.positive(getattr(self, name), f"--brax {name}")
        validate.seconds(self.entropy_cost, "--brax entropy_cost")  # finite, >= 0
        for name in ("discounting", "gae_lambda", "tau"):
            value = validate.number(getattr(self, name), f"--brax {name}", above=0.0)
            if value > 1.0:
                raise validate.BadInput(f"--brax {name} must be in (0, 1], got {value}")
        if self.max_grad_norm is not None:
            validate.positive(self.max_grad_norm, "--brax max_grad_norm")
        sizes = self.critic_hidden_sizes
        if sizes is not None and not (
            isinstance(sizes, tuple)
            and sizes
            and all(isinstance(s, int) and not isinstance(s, bool) and s >= 1 for s in sizes)
        ):
            raise validate.BadInput(
                f"--brax critic_hidden_sizes must be a non-empty list of integers >= 1, got {sizes}"
            )

    def to_dict(self) -> dict[str, Any]:
        return {
            k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()
        }

    def ppo_env_steps_per_training_step(self) -> int:
        return self.batch_size * self.num_minibatches * self.unroll_length


def brax_installed() -> bool:
    return importlib.util.find_spec("brax") is not None


@dataclasses.dataclass(frozen=True)
class SweepConfig:
    """What to train and evaluate. Budgets are env steps per seed (all envs together)."""

    preset: str = "smoke"
    out: str = "runs/smoke"
    tasks: tuple[str, ...] = ("lift",)
    variants: tuple[str, ...] = ("pghrl", "linear", "task_only")
    seeds: int = 2  # trained together in one program (vmapped)
    first_seed: int = 0
    td3_preset: str = "smoke"
    td3_overrides: tuple[tuple[str, Any], ...] = ()
    # Who trains the cells (LEARNERS): TD3, or Brax's PPO / SAC with BraxSettings (--brax).
    learner: str = "td3"
    brax_overrides: tuple[tuple[str, Any], ...] = ()
    num_envs: int = 16
    env_steps: int = 2048  # lift, per seed
    finetune_env_steps: int = 2048  # relocate / align, per seed, started from the lift policy
    align_env_steps: int | None = None  # align's own budget (None: finetune_env_steps)
    # relocate / align start from FOLDER/<task>/cloned/policy.msgpack (experiments.imitate: an actor
    # cloned from the scripted expert; every variant from the same one) instead of the lift cells.
    start_from: str | None = None
    episode_length: int | None = None  # None: the task's default (tasks.md)
    # Deterministic evaluation during training (learning curves); 0 turns it off, and the
    # curves then show the training episodes' own success (with exploration noise), saved as
    # "train/success" and labelled so in the summary. Saves one compile per cell on the GPU.
    eval_every_env_steps: int = 0
    # A metrics row per seed this often (TD3Config.log_every_env_steps, its epoch). Given (every
    # sweep preset gives one), it replaces the TD3 preset's; None: the TD3 preset's applies.
    log_every_env_steps: int | None = None
    eval_episodes: int = 16  # per seed, training distribution, during training
    final_eval_episodes: int = 16  # per seed and size (episodes numbered: sizes take turns)
    # Relative cube sizes for the final evaluation (Table II: -5 %, 0, +5 %; beyond: unseen).
    eval_sizes: tuple[float, ...] = (-0.05, 0.0, 0.05)
    lift_extra_eval_sizes: tuple[float, ...] = ()
    # TD3Config.checkpoint_every_env_steps: given, it replaces the TD3 preset's; None: the TD3
    # preset's applies (every TD3 preset: a checkpoint at the end of training only).
    checkpoint_every_env_steps: int | None = None
    render: bool = True
    progress: bool = True
    # Wall-clock cap per task's training call (all its variants train together); None: no cap.
    # A capped cell records the env steps it reached; re-running resumes it.
    max_train_seconds: float | None = None
    # A task that the cap above cuts keeps its checkpoints and skips its final evaluation, the
    # physics checks and the summary: the call that finishes it (budget or plateau) evaluates
    # once. The sweep stops after such a task (re-run to resume). Why: at 20 members the
    # post-training phase is 90-120 s of a GPU call, spent again on every intermediate call.
    defer_capped_evaluation: bool = False
    # Only (re)write summary.md/json and the plots from the cells already in --out; train nothing.
    report_only: bool = False
    # Train nothing and write nothing: make every check a training call makes (the saved config and
    # scene, the lift cells relocate/align start from) and say what each cell would do.
    check_only: bool = False
    # Train and evaluate only, no summary (several processes training into one folder; one
    # --report-only run summarises them afterwards).
    report: bool = True
    # TensorBoard event files beside each cell's metrics.jsonl (<cell>/tensorboard/).
    tensorboard: bool = True
    # EnvConfig fields of the training envs (e.g. per-episode physics randomisation ranges); the
    # final evaluation runs the nominal env (the scene's own physics, no observation noise).
    env_overrides: tuple[tuple[str, Any], ...] = ()
    # Held-out physics after training, at the training size: "friction=0.5" scales the hand-cube
    # friction, "mass=2" the cube mass. With the scene's own physics ("nominal") they run as one
    # program, the robustness curve, for the tasks of heldout_physics_tasks.
    heldout_physics: tuple[str, ...] = ()
    heldout_physics_tasks: tuple[str, ...] = ("lift",)
    # Physics engines of the final evaluation: "mjx" (training's) and "mujoco" (MuJoCo's C engine,
    # the same episodes at the training size, paired against MJX), for the tasks in the second field.
    final_eval_physics: tuple[str, ...] = ("mjx",)
    final_eval_physics_tasks: tuple[str, ...] = TASKS
    mujoco_eval_episodes: int = 50  # per seed, at the training size
    # End a task's training early once its training success has plateaued (experiments.training.plateau_rule).
    stop_on_plateau: bool = False
    # Stall watchdog: no progress (an epoch, a phase starting or ending) for this many seconds
    # stops the run with every thread's stack and exit code 3, resumable; 0 or None: off.
    stall_timeout: float | None = DEFAULT_STALL_SECONDS

    def __post_init__(self):
        for name in (
            "tasks",
            "variants",
            "eval_sizes",
            "lift_extra_eval_sizes",
            "td3_overrides",
            "brax_overrides",
            "env_overrides",
            "heldout_physics",
            "heldout_physics_tasks",
            "final_eval_physics",
            "final_eval_physics_tasks",
        ):
            v = getattr(self, name)
            if isinstance(v, list):
                object.__setattr__(
                    self, name, tuple(tuple(x) if isinstance(x, list) else x for x in v)
                )
        if self.start_from is not None:  # one spelling per folder: the saved config compares it
            object.__setattr__(self, "start_from", os.path.normpath(self.start_from))
        bad = [t for t in self.tasks if t not in TASKS]
        if bad or not self.tasks:
            raise ValueError(f"--tasks: unknown task(s) {bad}; choose from {list(TASKS)}")
        bad = [v for v in self.variants if v not in VARIANTS]
        if bad or not self.variants:
            raise ValueError(
                f"--variants: unknown variant(s) {bad}; choose from {sorted(VARIANTS)}"
            )
        if self.td3_preset not in TD3_PRESETS:
            raise ValueError(
                f"--td3-preset: unknown {self.td3_preset!r}; choose from {sorted(TD3_PRESETS)}"
            )
        for name in ("env_steps", "finetune_env_steps"):
            validate.count(getattr(self, name), _flag(name))
        for name in ("align_env_steps", *TD3_FIELDS_SET_HERE):  # None: the default
            if getattr(self, name) is not None:
                validate.count(getattr(self, name), _flag(name))
        validate.interval(self.eval_every_env_steps, "--eval-every-env-steps")
        validate.seeds(self.seeds)
        validate.seed(self.first_seed, "--first-seed")
        validate.seed(
            self.first_seed + self.seeds - 1, "the last seed (--first-seed + --seeds - 1)"
        )
        validate.count(self.num_envs, "--num-envs", validate.MAX_ENVS)
        for name in ("eval_episodes", "final_eval_episodes", "mujoco_eval_episodes"):
            validate.episodes(getattr(self, name), _flag(name))
        if self.episode_length is not None:
            validate.count(self.episode_length, "--episode-length", validate.MAX_EPISODE_LENGTH)
        for option, sizes in (
            ("--eval-sizes", self.eval_sizes),
            ("--lift-extra-eval-sizes", self.lift_extra_eval_sizes),
        ):
            for s in sizes:
                if not -0.5 < s < 0.5:  # NaN too
                    raise ValueError(
                        f"{option}: eval sizes are relative to {TRAINING_SIDE} m and must be in "
                        f"(-0.5, 0.5), got {s}"
                    )
        if 0.0 not in self.sizes_for("lift"):  # done.json, the curves' end and every table read it
            raise ValueError(
                f"--eval-sizes must include 0 (the training size), got {list(self.eval_sizes)}"
            )
        if self.max_train_seconds is not None:
            validate.seconds(
                self.max_train_seconds,
                "--max-train-seconds",
                " (0: stop after the first epoch; leave it out for no cap)",
            )
        if self.defer_capped_evaluation and self.max_train_seconds is None:
            raise ValueError(
                "--defer-capped-evaluation defers the evaluation of a task cut by "
                "--max-train-seconds: give --max-train-seconds too"
            )
        check_stall_seconds(self.stall_timeout)
        # Known fields of their types first (a wrong type fails deep in JAX otherwise), then the
        # configs' own range checks, now, before any work.
        validate.config_fields(TD3Config, self.td3_overrides, "--td3", TD3_FIELDS_SET_HERE)
        validate.config_fields(EnvConfig, self.env_overrides, "--env", ENV_FIELDS_SET_HERE)
        td3 = self.td3()
        self._check_learner()
        brax = self.learner != "td3"
        gamma = self.brax().discounting if brax else td3.gamma
        shaped = [v for v in self.variants if VARIANTS[v].potential_terms]
        if shaped and abs(gamma - RewardConfig().shaping_gamma) > 1e-12:
            raise ValueError(
                f"{shaped} shape with gamma {RewardConfig().shaping_gamma} (RewardConfig.shaping_gamma);"
                + (
                    f" Brax's discounting {gamma} (--brax discounting)"
                    if brax
                    else f" TD3's gamma {gamma}"
                )
                + " must equal it, or the shaping changes the optimal policy"
            )
        if td3.finetune_freeze_normalizer and "lift" in self.tasks:
            raise ValueError(
                "--td3 finetune_freeze_normalizer=true keeps an inherited normaliser fixed, and lift"
                " trains from scratch: run it without lift (relocate/align)"
            )
        # The evaluation env's sides, checked by the env's own rule now rather than after training.
        self.env_config("lift", cube_side_choices=self.eval_sides("lift"))
        self.env_config("lift", **dict(self.env_overrides))  # unknown or bad fields fail now
        bad = [t for t in self.heldout_physics_tasks if t not in TASKS]
        if bad:
            raise ValueError(
                f"--heldout-physics-tasks: unknown task(s) {bad}; choose from {list(TASKS)}"
            )
        labels = [label for label, _ in self.physics_conditions("lift")]
        if len(set(labels)) != len(labels):
            raise ValueError(f"--heldout-physics names a condition twice: {labels[1:]}")
        self.env_config("lift", **self.physics_env_fields("lift"))
        bad = [p for p in self.final_eval_physics if p not in ("mjx", "mujoco")]
        if bad or "mjx" not in self.final_eval_physics:
            raise ValueError(
                f"--final-eval-physics: a comma list of mjx (required) and mujoco, got "
                f"{list(self.final_eval_physics)}"
            )

    def _check_learner(self) -> None:
        """--learner and --brax: a known learner, known BraxSettings fields of their types, and
        what a Brax learner cannot do (yet) refused now, before any work."""
        validate.choice(self.learner, "--learner", LEARNERS)
        validate.config_fields(BraxSettings, self.brax_overrides, "--brax", BRAX_FIELDS_SET_HERE)
        if self.learner == "td3":
            if self.brax_overrides:
                raise ValueError("--brax sets Brax's learners: add --learner brax_ppo or brax_sac")
            return
        brax = self.brax()
        name = f"--learner {self.learner}"
        if self.td3().network_dtype != "float32":
            raise ValueError(f"{name} trains float32 networks: drop --td3 network_dtype")
        others = [t for t in self.tasks if t != "lift"]
        if others or self.start_from:
            raise ValueError(
                f"{name} trains lift only: relocate and align fine-tune a lift policy, which only "
                "--learner td3 does for now ("
                + (f"--tasks lift, not {','.join(self.tasks)}" if others else "no --start-from")
                + ")"
            )
        if self.defer_capped_evaluation:
            raise ValueError(
                f"{name} keeps no checkpoints, so a capped cell cannot resume to be evaluated "
                "later: leave out --defer-capped-evaluation"
            )
        if self.stop_on_plateau:
            raise ValueError(
                f"{name} trains each seed in a call of its own, so its seeds cannot stop together "
                "on a plateau: pass --no-stop-on-plateau"
            )
        budget = self.budget("lift")
        if self.learner == "brax_ppo":
            step = brax.ppo_env_steps_per_training_step()
            if budget < step:
                raise ValueError(
                    f"--env-steps {budget:,} is less than one Brax PPO training step (batch_size "
                    f"{brax.batch_size} x num_minibatches {brax.num_minibatches} x unroll_length "
                    f"{brax.unroll_length} = {step:,} env steps): raise --env-steps or lower those "
                    "with --brax"
                )
            if (brax.batch_size * brax.num_minibatches) % self.num_envs:
                raise ValueError(
                    f"Brax PPO needs batch_size x num_minibatches ({brax.batch_size} x "
                    f"{brax.num_minibatches}) to be a multiple of --num-envs {self.num_envs}"
                )
        else:
            prefill = math.ceil(brax.min_replay_size / self.num_envs) * self.num_envs
            if budget <= prefill:
                raise ValueError(
                    f"--env-steps {budget:,} leaves Brax SAC nothing to train after filling its "
                    f"buffer to min_replay_size {brax.min_replay_size:,} ({prefill:,} env steps at "
                    f"{self.num_envs} envs): raise --env-steps or lower --brax min_replay_size"
                )
            if self.max_train_seconds is not None:
                raise ValueError(
                    f"{name}: --max-train-seconds needs the params between Brax's epochs, which "
                    "Brax's SAC does not hand out: leave it out (or use --learner brax_ppo)"
                )

    def brax(self) -> BraxSettings:
        """Brax's settings: the defaults with --brax's fields."""
        return BraxSettings(**dict(self.brax_overrides))

    def eval_sides(self, task: str) -> tuple[float, ...]:
        """Cube sides [m] of the final evaluation, in the order of ``sizes_for``."""
        return tuple(round(TRAINING_SIDE * (1 + s), 6) for s in self.sizes_for(task))

    def physics_conditions(self, task: str) -> list[tuple[str, tuple[float, float]]]:
        """The physics checks' conditions of ``task``: (label, (friction, mass) scales), the
        scene's own physics ("nominal") first, then its held-out physics."""
        specs = self.heldout_physics if task in self.heldout_physics_tasks else ()
        return [(NOMINAL, (1.0, 1.0))] + [(spec, heldout_scales(spec)) for spec in specs]

    def physics_env_fields(self, task: str) -> dict[str, Any]:
        """EnvConfig fields of the physics checks' env: the training size, each numbered episode
        at a condition of ``physics_conditions`` in turn."""
        conditions = tuple(scales for _, scales in self.physics_conditions(task))
        return {"fixed_cube_side": TRAINING_SIDE, "physics_conditions": conditions}

    def td3(self) -> TD3Config:
        """The TD3 preset with --td3's fields and the sweep's own TD3 fields (TD3_FIELDS_SET_HERE)
        where given."""
        over = dict(self.td3_overrides)
        for name in TD3_FIELDS_SET_HERE:
            if getattr(self, name) is not None:
                over[name] = getattr(self, name)
        return td3_preset(self.td3_preset, **over)

    def env_config(self, task: str, **overrides) -> EnvConfig:
        overrides = {k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()}
        return EnvConfig(task=task, episode_length=self.episode_length, **overrides)

    def sizes_for(self, task: str) -> tuple[float, ...]:
        if task != "lift":  # the paper tests size generalisation on lift only
            return (0.0,)
        return tuple(sorted(set(self.eval_sizes + self.lift_extra_eval_sizes)))

    def budget(self, task: str) -> int:
        if task == "align" and self.align_env_steps is not None:
            return self.align_env_steps
        return self.env_steps if task == "lift" else self.finetune_env_steps

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["td3_overrides"] = dict(self.td3_overrides)
        d["brax_overrides"] = dict(self.brax_overrides)
        d["env_overrides"] = dict(self.env_overrides)
        return d

    def train_env_overrides(self) -> dict[str, Any]:
        """EnvConfig fields of the training envs (JSON lists as the tuples EnvConfig holds)."""
        return {k: tuple(v) if isinstance(v, list) else v for k, v in self.env_overrides}


HELDOUT_SCALES = ("friction", "mass")  # (friction, mass): EnvConfig.physics_conditions' order
NOMINAL = "nominal"  # the physics checks' label of the scene's own physics


def heldout_scales(spec: str) -> tuple[float, float]:
    """ "friction=0.5" -> (0.5, 1.0), "mass=2" -> (1.0, 2.0); ValueError naming the choices."""
    name, _, value = spec.partition("=")
    if name not in HELDOUT_SCALES or not value:
        raise ValueError(
            f"held-out physics {spec!r}: use NAME=SCALE with NAME in {list(HELDOUT_SCALES)}"
        )
    try:
        scale = float(value)
    except ValueError:
        raise ValueError(f"held-out physics {spec!r}: the scale must be a number") from None
    return (scale, 1.0) if name == "friction" else (1.0, scale)


def size_label(rel: float) -> str:
    """'-5%', '0%', '+5%': the labels the report reads (the training size is '0%')."""
    pct = round(rel * 100)
    return "0%" if pct == 0 else f"{pct:+d}%"


PRESETS: dict[str, dict[str, Any]] = {
    # The main job of a fresh clone, CPU, minutes: every stage of the pipeline on lift (one joint
    # program of 3 variants x 2 seeds, final evaluation at 3 sizes, plots, filmstrip, summary) with
    # tiny budgets. Numbers from it say nothing about the methods.
    "smoke": dict(env_steps=768, log_every_env_steps=256, final_eval_episodes=2),
    # The paper's study: TD3 Table I hyper-parameters, lift with per-size evaluation, then
    # relocation and alignment fine-tuned from the lift policy. One env, as in the paper.
    "paper": dict(
        out="runs/paper",
        tasks=("lift", "relocate", "align"),
        seeds=5,
        td3_preset="paper",
        num_envs=1,
        env_steps=1_000_000,
        finetune_env_steps=1_000_000,
        eval_every_env_steps=20_000,
        log_every_env_steps=5_000,
        eval_episodes=20,
        final_eval_episodes=100,
        lift_extra_eval_sizes=(-0.15, 0.15),
        checkpoint_every_env_steps=100_000,
    ),
    # One GPU: thousands of envs, the parallel TD3 preset, the three paper variants and ours
    # (the hierarchy as potential-based shaping: under this randomisation and exploration it
    # learns lift on 5 of 5 seeds, docs/research_log.md 2026-12-24) trained together per task.
    # Budgets from the squeeze-gated cells' learning curves (docs/gpu.md, "The full study").
    # Plateau stopping ends early.
    "gpu": dict(
        out="runs/gpu",
        tasks=("lift", "relocate", "align"),
        seeds=5,
        td3_preset="parallel",
        # Exploration wide and slow enough to lift a grasped cube by chance: at the parallel
        # preset's noise (std <= 0.4, white) a seed hovering over a graspable cube never raised it
        # a millimetre and stayed there; with these, 5 of 5 seeds learn lift under the
        # randomisation below (docs/research_log.md, 2026-12-24, "exploration").
        td3_overrides=(("exploration_noise_max", 0.8), ("exploration_noise_correlation", 0.9)),
        variants=("pghrl", "linear", "task_only", "pghrl_pbrs"),
        num_envs=2048,
        env_steps=6_000_000,
        finetune_env_steps=12_000_000,
        align_env_steps=24_000_000,
        stop_on_plateau=True,
        eval_every_env_steps=0,
        log_every_env_steps=262_144,
        eval_episodes=64,
        final_eval_episodes=200,
        lift_extra_eval_sizes=(-0.15, 0.15),
        checkpoint_every_env_steps=1_000_000,
        # Per-episode randomisation (after MuJoCo Playground's LEAP hand: x U(0.8, 1.2); friction
        # wider, inside the held-out 0.5x / 1.5x), reached by a curriculum: each env starts at the
        # scene's physics and widens after each success (docs/modelling.md says why).
        env_overrides=(
            ("friction_scale_range", (0.6, 1.4)),
            ("mass_scale_range", (0.8, 1.2)),
            ("actuator_gain_scale_range", (0.8, 1.2)),
            ("joint_damping_scale_range", (0.8, 1.2)),
            ("obs_noise_std", 0.01),
            ("physics_curriculum_successes", 5),
            # MJX's solver on the 20 deepest contacts: a grasp touches at most 17-18, so the cap
            # was full in 0.02 % of training steps, and the env step runs 1.87x as fast on an
            # H200 (docs/gpu.md, "The contact cap"). Evaluations run the scene uncapped.
            ("max_contacts", 20),
        ),
        # The robustness curve: friction 0.3x-2x and mass 0.5x-3x, one at a time.
        heldout_physics=(
            "friction=0.3",
            "friction=0.5",
            "friction=0.75",
            "friction=1.5",
            "friction=2",
            "mass=0.5",
            "mass=2",
            "mass=3",
        ),
        # Every task's final evaluation also in MuJoCo's C engine (relocation and alignment at
        # the scene's physics only: the robustness curve is lift's).
        final_eval_physics=("mjx", "mujoco"),
    ),
}


def _parse_list(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


def _parse_floats(text: str) -> tuple[float, ...]:
    try:
        return tuple(float(x) for x in _parse_list(text))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers, got {text!r}"
        ) from None


def override_parser(option: str):
    """argparse type of --td3 / --env: FIELD=VALUE, the value as JSON (else the text itself)."""

    def parse(text: str) -> tuple[str, Any]:
        key, eq, value = text.partition("=")
        if not eq or not key.strip():
            raise argparse.ArgumentTypeError(f"expected FIELD=VALUE, got {text!r}")
        if value.strip() in ("None", "none"):  # Python's spelling of JSON's null (Optional fields)
            return key.strip(), None
        try:
            parsed = json.loads(value)
        except json.JSONDecodeError:
            parsed = value
        if isinstance(parsed, list):
            parsed = tuple(parsed)
        return key.strip(), parsed

    return parse


def build_parser() -> argparse.ArgumentParser:
    p = validate.Parser(
        prog=validate.prog("experiments.sweep"),
        description="Train every reward variant on every task over several seeds, evaluate per cube "
        "size, and write a results folder (summary.md, summary.json, plots) a person can read.",
    )
    p.add_argument("--preset", default="smoke", help=f"one of {sorted(PRESETS)} (default smoke)")
    p.add_argument(
        "--out", type=validate.path_arg, help="results folder (re-running into it resumes)"
    )
    p.add_argument("--tasks", type=_parse_list, help=f"comma list from {list(TASKS)}")
    p.add_argument("--variants", type=_parse_list, help=f"comma list from {sorted(VARIANTS)}")
    p.add_argument("--seeds", type=validate.parse_int, help="number of seeds (trained together)")
    p.add_argument("--first-seed", type=validate.parse_int)
    p.add_argument("--td3-preset", help=f"one of {sorted(TD3_PRESETS)}")
    p.add_argument(
        "--td3",
        type=override_parser("--td3"),
        action="append",
        metavar="FIELD=VALUE",
        help="override a TD3Config field (repeatable), e.g. --td3 batch_size=512; "
        "values are JSON (null or None for an unset optional field)",
    )
    p.add_argument(
        "--learner",
        metavar="NAME",
        help=f"who trains the cells: one of {list(LEARNERS)} (default td3); brax_ppo and brax_sac "
        "are Brax's PPO and SAC (pip install -e .[brax]) with the TD3 config's actor, lift only, "
        "no checkpoints (a capped cell trains again from the start)",
    )
    p.add_argument(
        "--brax",
        type=override_parser("--brax"),
        action="append",
        metavar="FIELD=VALUE",
        help="override a BraxSettings field (repeatable), e.g. --brax batch_size=256; values are "
        "JSON (null or None for an unset optional field)",
    )
    p.add_argument("--num-envs", type=validate.parse_int)
    p.add_argument("--env-steps", type=validate.parse_int, help="lift budget per seed (env steps)")
    p.add_argument(
        "--finetune-env-steps", type=validate.parse_int, help="relocate/align budget per seed"
    )
    p.add_argument(
        "--align-env-steps",
        type=validate.parse_int,
        help="align's budget per seed (default: --finetune-env-steps)",
    )
    p.add_argument(
        "--start-from",
        metavar="FOLDER",
        type=validate.path_arg,
        help=f"relocate/align start from FOLDER/<task>/{CELL}/{POLICY_FILE} (python -m experiments.imitate) "
        "instead of the lift cells",
    )
    p.add_argument("--episode-length", type=validate.parse_int)
    p.add_argument(
        "--eval-every-env-steps", type=validate.parse_int, help="0: no evaluation during training"
    )
    p.add_argument(
        "--log-every-env-steps",
        type=validate.parse_int,
        help="a metrics row per seed this often (more often where the evaluation or checkpoint "
        "interval is shorter; default: the preset's)",
    )
    p.add_argument("--eval-episodes", type=validate.parse_int)
    p.add_argument("--final-eval-episodes", type=validate.parse_int)
    p.add_argument("--eval-sizes", type=_parse_floats, help="relative sizes, e.g. -0.05,0,0.05")
    p.add_argument("--lift-extra-eval-sizes", type=_parse_floats)
    p.add_argument(
        "--checkpoint-every-env-steps",
        type=validate.parse_int,
        help="default: the preset's (smoke: only at the end of training)",
    )
    p.add_argument(
        "--max-train-seconds", type=validate.parse_float, help="wall-clock cap per cell's training"
    )
    p.add_argument(
        "--defer-capped-evaluation",
        action="store_true",
        help="a task cut by --max-train-seconds keeps its checkpoints and is evaluated by the call "
        "that finishes it; the sweep stops there (re-run to resume)",
    )
    p.add_argument("--no-render", action="store_true", help="skip the rollout filmstrip")
    p.add_argument("--no-tensorboard", action="store_true", help="no TensorBoard event files")
    p.add_argument(
        "--env",
        type=override_parser("--env"),
        action="append",
        metavar="FIELD=VALUE",
        help="an EnvConfig field of the training envs (repeatable), e.g. --env "
        "friction_scale_range=[0.8,1.1]; values are JSON",
    )
    p.add_argument(
        "--heldout-physics",
        type=_parse_list,
        help="held-out physics after training (training size), e.g. friction=0.5,mass=2",
    )
    p.add_argument(
        "--heldout-physics-tasks",
        type=_parse_list,
        help="the tasks that run the held-out physics (default lift)",
    )
    p.add_argument(
        "--final-eval-physics",
        type=_parse_list,
        help="mjx or mjx,mujoco (also MuJoCo's C engine, paired with MJX, every task of the call)",
    )
    p.add_argument(
        "--mujoco-eval-episodes",
        type=validate.parse_int,
        help="C-engine episodes per seed (training size)",
    )
    p.add_argument(
        "--stop-on-plateau",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="end a task early once its training success has plateaued (gpu preset: on)",
    )
    p.add_argument("--no-progress", action="store_true")
    p.add_argument(
        "--stall-timeout",
        type=validate.parse_float,
        metavar="SECONDS",
        help="stop with every thread's stack (exit 3, resumable) after this long without "
        "progress (default 900; 0: off)",
    )
    p.add_argument(
        "--coordinator",
        metavar="HOST:PORT",
        help="jax.distributed: process 0's address, the same for every process of one "
        "run (auto: the cluster's, as JAX detects it; docs/gpu.md)",
    )
    p.add_argument(
        "--num-processes",
        type=validate.parse_int,
        help="jax.distributed: processes of the run (1: one)",
    )
    p.add_argument(
        "--process-id", type=validate.parse_int, help="jax.distributed: this process's rank, 0..N-1"
    )
    p.add_argument(
        "--no-report",
        action="store_true",
        help="train and evaluate, but leave summary and plots to a later --report-only run",
    )
    p.add_argument(
        "--report-only",
        action="store_true",
        help="train nothing: rewrite summary.md/json and plots from the cells in --out",
    )
    p.add_argument(
        "--check-only",
        action="store_true",
        help="train and write nothing: check the options against --out (saved config, scene, "
        "lift cells to fine-tune) and say what each cell would do",
    )
    validate.add_debug(p)
    return p


def resolve(argv=None) -> SweepConfig:
    """Preset, then command-line overrides; errors name the problem and the choices."""
    args = build_parser().parse_args(argv)
    check_arguments(args)
    if args.preset not in PRESETS:
        raise ValueError(f"--preset: unknown preset {args.preset!r}; choose from {sorted(PRESETS)}")
    values = dict(PRESETS[args.preset], preset=args.preset)
    values.setdefault("out", f"runs/{args.preset}")
    for field in (
        "out",
        "tasks",
        "variants",
        "seeds",
        "first_seed",
        "td3_preset",
        "learner",
        "num_envs",
        "env_steps",
        "finetune_env_steps",
        "align_env_steps",
        "start_from",
        "episode_length",
        "eval_every_env_steps",
        "log_every_env_steps",
        "eval_episodes",
        "final_eval_episodes",
        "eval_sizes",
        "lift_extra_eval_sizes",
        "checkpoint_every_env_steps",
        "max_train_seconds",
        "stall_timeout",
    ):
        v = getattr(args, field)
        if v is not None:
            values[field] = v
    # The command line's fields replace the preset's (each field once: config.json keeps a dict).
    if args.td3:
        values["td3_overrides"] = tuple(
            {**dict(values.get("td3_overrides", ())), **dict(args.td3)}.items()
        )
    if args.brax:
        values["brax_overrides"] = tuple(
            {**dict(values.get("brax_overrides", ())), **dict(args.brax)}.items()
        )
    if args.no_render:
        values["render"] = False
    if args.no_tensorboard:
        values["tensorboard"] = False
    if args.env:
        values["env_overrides"] = tuple(
            {**dict(values.get("env_overrides", ())), **dict(args.env)}.items()
        )
    if args.heldout_physics is not None:
        values["heldout_physics"] = args.heldout_physics
    if args.heldout_physics_tasks is not None:
        values["heldout_physics_tasks"] = args.heldout_physics_tasks
    if args.final_eval_physics is not None:
        values["final_eval_physics"] = args.final_eval_physics
        values["final_eval_physics_tasks"] = TASKS
    if args.mujoco_eval_episodes is not None:
        values["mujoco_eval_episodes"] = args.mujoco_eval_episodes
    if args.stop_on_plateau is not None:
        values["stop_on_plateau"] = args.stop_on_plateau
    if args.no_progress:
        values["progress"] = False
    if args.report_only:
        values["report_only"] = True
    if args.no_report:
        values["report"] = False
    if args.defer_capped_evaluation:
        values["defer_capped_evaluation"] = True
    if args.check_only:
        if args.report_only:
            raise ValueError(
                "--check-only and --report-only: choose one (the first checks a training call, "
                "the second summarises finished cells)"
            )
        values["check_only"] = True
    config = SweepConfig(**values)
    if config.learner != "td3" and not config.report_only and not brax_installed():
        raise validate.BadInput(
            f"--learner {config.learner} trains with Brax, which is not installed: "
            'pip install -e ".[brax]"'
        )
    validate.writable_folder(config.out, "--out")
    return config


def check_arguments(args: argparse.Namespace) -> None:
    """What only the command line can get wrong (a preset or a saved config cannot): fields
    given twice, the jax.distributed settings."""
    validate.no_repeats(args.td3 or (), "--td3")
    validate.no_repeats(args.env or (), "--env")
    validate.no_repeats(args.brax or (), "--brax")
    validate.coordinator(args.coordinator)
    if args.num_processes is not None:
        validate.count(args.num_processes, "--num-processes", 65_536)
    if args.process_id is not None:
        validate.integer(args.process_id, "--process-id", 0, 65_535)
