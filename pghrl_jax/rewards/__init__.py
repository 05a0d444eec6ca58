"""Reward terms, gates and variants: pure functions of ``pghrl_jax.types.RewardInputs``.

The env calls ``compute_reward(params, inputs, config) -> (reward, metrics)`` with the episode's
``RewardParams`` (a variant as arrays: ``variant_params(name)``); the grasp quality in
``inputs.quality`` is the env's, computed once per step. Modules: ``config`` (constants), ``terms`` (components and their
normalisations), ``gates`` (the hierarchy, eqs. 5-7, and the stage), ``variants`` (variants as data,
one evaluator).
"""

from pghrl_jax.rewards.config import DEFAULT_TERM_SCALES, RewardConfig
from pghrl_jax.rewards.gates import GATE_NAMES, compute_gates, stage
from pghrl_jax.rewards.terms import TERM_NAMES, compute_terms
from pghrl_jax.rewards.variants import (
    VARIANTS,
    GateSpec,
    RewardFn,
    RewardParams,
    RewardVariant,
    compute_reward,
    get_variant,
    make_reward_fn,
    stack_params,
    variant_params,
)

__all__ = [
    "DEFAULT_TERM_SCALES",
    "GATE_NAMES",
    "TERM_NAMES",
    "VARIANTS",
    "GateSpec",
    "RewardConfig",
    "RewardFn",
    "RewardParams",
    "RewardVariant",
    "compute_gates",
    "compute_reward",
    "compute_terms",
    "get_variant",
    "make_reward_fn",
    "stack_params",
    "stage",
    "variant_params",
]
