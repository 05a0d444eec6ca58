"""Every TD3 hyper-parameter in one frozen, validated dataclass, plus named presets.

A config is a value: it is hashed to cache compiled programs, saved as JSON beside
checkpoints and compared on resume, so it holds only plain numbers, strings, bools and tuples.
"""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

from pghrl_jax.fields import check_known_fields
from pghrl_jax.files import jsonable

MATMUL_PRECISIONS = ("default", "high", "highest")
NETWORK_DTYPES = ("float32", "bfloat16")


@dataclasses.dataclass(frozen=True)
class TD3Config:
    """TD3 (Fujimoto et al. 2018) with the knobs FastTD3 adds for thousands of parallel envs.

    Units: every ``*_env_steps`` count is per seed and summed over that seed's envs, so one
    training step (all ``num_envs`` envs act once) advances it by ``num_envs``.
    """

    # TD3 core (Table I of the paper for the ``paper`` preset).
    gamma: float = 0.99
    tau: float = (
        0.005  # Polyak factor of the target networks: target <- tau*online + (1-tau)*target
    )
    actor_learning_rate: float = 1e-3
    critic_learning_rate: float = 1e-3
    batch_size: int = 256  # transitions per gradient update, summed over devices
    buffer_size: int = 1_000_000  # replay capacity per seed, summed over devices
    policy_delay: int = 2  # actor and targets update on every policy_delay-th critic update
    exploration_noise_min: float = 0.1  # Gaussian action-noise std; per env, re-drawn uniformly
    exploration_noise_max: float = 0.1  # in [min, max] at every episode start (FastTD3)
    # AR(1) coefficient of each env's exploration noise from one env step to the next: 0 is
    # TD3's white noise; rho keeps a deviation for about 1 / (1 - rho) steps (td3/exploration.py).
    exploration_noise_correlation: float = 0.0
    target_noise: float = 0.2  # target policy smoothing std
    target_noise_clip: float = 0.5
    updates_per_step: int = 1  # gradient updates after every training step
    learning_starts: int = 10_000  # env steps of uniform random actions before any update
    num_critics: int = 2  # clipped double-Q takes the min over all of them
    # Fine-tuning from an actor alone (a policy file, no critic): the fresh critic first learns
    # the new task's values with the inherited actor frozen for this many env steps per seed
    # after learning starts, so its untrained gradients cannot wreck that actor. Unused otherwise.
    # Fixed when the run starts (a training-step count in the state): resumes keep the original.
    critic_warmup_env_steps: int = 50_000
    # Fine-tuning (either kind), the inherited observation normaliser. finetune_normalizer_count:
    # an int re-weights all the inherited statistics to that many observations per seed
    # (normalizer_reweight), so the new task's own observations take over every feature within
    # a few hundred training steps; None keeps the source count (lift's 6M: the statistics then
    # barely move). finetune_refit_rms: features whose new-task first observations (the resets)
    # have a normalised RMS above it take those observations' mean and variance at once
    # (normalizer_refit_misfits: lift's target height, std 1 mm, is clipped in every relocate
    # observation); None refits nothing. Default: re-weight to 65,536, no refit: it learned
    # relocation better than the refit alone, though the refit keeps more of the lift grasp at the
    # start (docs/research_log.md; experiments/studies/finetune_start.py). Resumes keep their
    # normaliser.
    finetune_refit_rms: float | None = None
    finetune_normalizer_count: int | None = 65_536
    # Fine-tuning only: the inherited normaliser (after the two rules above) stays fixed, as
    # TD3+BC fixes its states' statistics. Why: a frozen cloned actor lost much of its success
    # while only the re-weighted normaliser had changed, from the first steps of every env's
    # first episode (docs/research_log.md, TD3+BC fine-tuning of the DAgger clones).
    finetune_freeze_normalizer: bool = False

    # TD3+BC (Fujimoto & Gu 2021): the actor also regresses onto the buffer's actions, weighted so
    # that bc_alpha / mean|Q| scales the Q term (their alpha 2.5; larger: less pull). None: plain
    # TD3. Why: fine-tuning a cloned actor with plain TD3 lost its grasp (docs/research_log.md);
    # the pull keeps the actor near the behaviour that filled the buffer while the critic's
    # gradient moves it.
    bc_alpha: float | None = None

    # Optimisation extras (off in ``paper``).
    reward_scale: float = 1.0
    max_grad_norm: float | None = None  # global-norm gradient clipping; None disables
    weight_decay: float = 0.0  # > 0 switches Adam to AdamW

    # Networks.
    actor_hidden_sizes: tuple[int, ...] = (256, 256)
    critic_hidden_sizes: tuple[int, ...] = (256, 256)
    layer_norm: bool = False  # LayerNorm after every hidden Dense (actor and critics)
    # Matmul precision of the networks only (physics keeps JAX_DEFAULT_MATMUL_PRECISION, which
    # must be "highest" for MJX on GPUs). "default" lets GPUs use TF32 (FastTD3 trains in
    # bf16); on CPUs all three are exact float32.
    matmul_precision: str = "highest"
    # The networks' compute dtype: "bfloat16" runs their layers in bf16 (parameters, LayerNorm
    # statistics, outputs, losses and Adam stay float32), as FastTD3 trains; physics is untouched.
    network_dtype: str = "float32"

    # Observation normalisation (running mean/std over every observation the envs emit).
    normalize_observations: bool = False
    normalizer_clip: float = 10.0  # normalised observations are clipped to +-this

    # Bookkeeping.
    # One compiled epoch (shortened to the evaluation or checkpoint interval where shorter);
    # metrics, evaluation and checkpoints at its end. In a sweep, SweepConfig's fields of the same
    # names replace these two where given (experiments.config.TD3_FIELDS_SET_HERE).
    log_every_env_steps: int = 10_000
    checkpoint_every_env_steps: int | None = None  # None: only at the end of training
    keep_checkpoints: int = 2
    save_replay: bool = (
        False  # include the replay buffer in checkpoints (needed for bit-exact resume)
    )
    success_metric: str = "success"  # eval metric shown in the progress bar

    def __post_init__(self) -> None:
        # JSON and callers may hand lists; store tuples so the config stays hashable.
        for name in ("actor_hidden_sizes", "critic_hidden_sizes"):
            value = getattr(self, name)
            if isinstance(value, list):
                object.__setattr__(self, name, tuple(value))
        _validate(self)

    def to_dict(self) -> dict[str, Any]:
        return jsonable(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> TD3Config:
        check_known_fields(cls, values)
        return cls(**values)

    @classmethod
    def from_json(cls, text: str) -> TD3Config:
        return cls.from_dict(json.loads(text))


# Fields that only steer the host loop; programs differing only in them are the same program.
# critic_warmup_env_steps reaches the training program as a counter (Counters.actor_frozen_train_steps).
HOST_ONLY_FIELDS = (
    "log_every_env_steps",
    "checkpoint_every_env_steps",
    "keep_checkpoints",
    "save_replay",
    "success_metric",
    "critic_warmup_env_steps",
    "finetune_normalizer_count",
    "finetune_refit_rms",
)


def program_config(config: TD3Config) -> TD3Config:
    """`config` with the host-only fields at their defaults: the key of the compiled-program caches,
    so that runs differing only in how the host loop is steered share executables."""
    defaults = TD3Config()
    return dataclasses.replace(config, **{f: getattr(defaults, f) for f in HOST_ONLY_FIELDS})


def _validate(c: TD3Config) -> None:
    def fail(field: str, requirement: str) -> None:
        raise ValueError(f"TD3Config.{field} = {getattr(c, field)!r}: {requirement}")

    def is_int(v: Any) -> bool:
        return isinstance(v, int) and not isinstance(v, bool)

    def is_real(v: Any) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

    for field in (
        "gamma",
        "tau",
        "actor_learning_rate",
        "critic_learning_rate",
        "exploration_noise_min",
        "exploration_noise_max",
        "exploration_noise_correlation",
        "target_noise",
        "target_noise_clip",
        "reward_scale",
        "weight_decay",
        "normalizer_clip",
    ):
        if not is_real(getattr(c, field)):
            fail(field, "must be a finite number")
    for field in (
        "batch_size",
        "buffer_size",
        "policy_delay",
        "updates_per_step",
        "learning_starts",
        "num_critics",
        "log_every_env_steps",
        "keep_checkpoints",
    ):
        if not is_int(getattr(c, field)):
            fail(field, "must be an int")
    for field in (
        "layer_norm",
        "normalize_observations",
        "save_replay",
        "finetune_freeze_normalizer",
    ):
        if not isinstance(getattr(c, field), bool):
            fail(field, "must be a bool")

    if not 0.0 <= c.gamma < 1.0:
        fail("gamma", "must be in [0, 1)")
    if not 0.0 < c.tau <= 1.0:
        fail("tau", "must be in (0, 1]")
    for field in ("actor_learning_rate", "critic_learning_rate", "reward_scale", "normalizer_clip"):
        if getattr(c, field) <= 0:
            fail(field, "must be > 0")
    for field in (
        "batch_size",
        "buffer_size",
        "policy_delay",
        "updates_per_step",
        "log_every_env_steps",
        "keep_checkpoints",
    ):
        if getattr(c, field) < 1:
            fail(field, "must be >= 1")
    for field in ("learning_starts", "critic_warmup_env_steps"):
        if not (is_int(getattr(c, field)) and getattr(c, field) >= 0):
            fail(field, "must be an int >= 0")
    if c.finetune_normalizer_count is not None and not (
        is_int(c.finetune_normalizer_count) and c.finetune_normalizer_count >= 0
    ):
        fail("finetune_normalizer_count", "must be None or an int >= 0")
    if c.finetune_refit_rms is not None and not (
        is_real(c.finetune_refit_rms) and c.finetune_refit_rms > 0
    ):
        fail("finetune_refit_rms", "must be None or a finite number > 0")
    if c.num_critics < 2:
        fail("num_critics", "must be >= 2 (clipped double-Q needs at least two critics)")
    for field in ("exploration_noise_min", "target_noise", "target_noise_clip", "weight_decay"):
        if getattr(c, field) < 0:
            fail(field, "must be >= 0")
    if c.exploration_noise_max < c.exploration_noise_min:
        fail(
            "exploration_noise_max", f"must be >= exploration_noise_min ({c.exploration_noise_min})"
        )
    if not 0.0 <= c.exploration_noise_correlation < 1.0:
        fail("exploration_noise_correlation", "must be in [0, 1) (0: white noise)")
    if c.batch_size > c.buffer_size:
        fail("batch_size", f"must be <= buffer_size ({c.buffer_size})")
    if c.bc_alpha is not None and not (is_real(c.bc_alpha) and c.bc_alpha > 0):
        fail("bc_alpha", "must be None or a finite number > 0")
    if c.max_grad_norm is not None and not (is_real(c.max_grad_norm) and c.max_grad_norm > 0):
        fail("max_grad_norm", "must be None or a finite number > 0")
    if c.checkpoint_every_env_steps is not None and not (
        is_int(c.checkpoint_every_env_steps) and c.checkpoint_every_env_steps >= 1
    ):
        fail("checkpoint_every_env_steps", "must be None or an int >= 1")
    for field in ("actor_hidden_sizes", "critic_hidden_sizes"):
        sizes = getattr(c, field)
        if not (
            isinstance(sizes, tuple)
            and len(sizes) >= 1
            and all(is_int(s) and s >= 1 for s in sizes)
        ):
            fail(field, "must be a non-empty tuple of ints >= 1")
    if c.matmul_precision not in MATMUL_PRECISIONS:
        fail("matmul_precision", f"must be one of {MATMUL_PRECISIONS}")
    if c.network_dtype not in NETWORK_DTYPES:
        fail("network_dtype", f"must be one of {NETWORK_DTYPES}")
    if not (isinstance(c.success_metric, str) and c.success_metric):
        fail("success_metric", "must be a non-empty string")


PRESETS: dict[str, TD3Config] = {
    # Table I of the paper: one env, one update per env step. Network sizes and the
    # 10k-step random warm-up are Fujimoto et al. (2018)'s, not from the paper's table.
    "paper": TD3Config(),
    # Thousands of envs on one GPU, after FastTD3 (Seo et al. 2025): large batches, several
    # updates per step, per-env noise scales, observation normalisation, wider nets with
    # LayerNorm, faster target tracking because each update sees much more fresh data.
    "parallel": TD3Config(
        actor_learning_rate=3e-4,
        critic_learning_rate=3e-4,
        batch_size=8192,
        buffer_size=2_000_000,
        tau=0.05,
        exploration_noise_min=0.05,
        exploration_noise_max=0.4,
        updates_per_step=4,
        learning_starts=65_536,
        critic_warmup_env_steps=262_144,  # 128 training steps, 512 critic updates at 2,048 envs
        actor_hidden_sizes=(512, 256, 128),
        critic_hidden_sizes=(1024, 512, 256),
        layer_norm=True,
        matmul_precision="default",  # TF32 networks on GPUs (bench_train --compare-precision measures it)
        normalize_observations=True,
        max_grad_norm=10.0,
        log_every_env_steps=1_048_576,
    ),
    # Tiny, for CPU tests and demos.
    "smoke": TD3Config(
        batch_size=64,
        buffer_size=20_000,
        learning_starts=256,
        actor_hidden_sizes=(32, 32),
        critic_hidden_sizes=(32, 32),
        log_every_env_steps=512,
    ),
}


def td3_preset(name: str, **overrides: Any) -> TD3Config:
    """A preset with some fields replaced; unknown presets or fields raise a ValueError."""
    if name not in PRESETS:
        raise ValueError(f"unknown TD3 preset {name!r}; presets: {sorted(PRESETS)}")
    check_known_fields(TD3Config, overrides)
    return dataclasses.replace(PRESETS[name], **overrides)
