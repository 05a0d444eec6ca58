"""Reward variants as data, evaluated by one function.

A ``RewardVariant`` lists ``(term, weight, gate)`` triples. The reward is

    sum over the variant's terms of  scale(term) * weight * gate_value * raw_term

with ``scale`` from ``RewardConfig.term_scales`` (shared by every variant), ``raw_term`` from
``terms.compute_terms`` and ``gate_value`` from ``gates.compute_gates``: a gate is ``None``
(always 1), a gate name, or a weighted combination ``((gate_name, weight), ...)`` (soft
hierarchies). Adding a variant is adding a value to ``VARIANTS``.

Shipped variants (paper section IV.B):

- ``pghrl``: the paper's logical hierarchy: r_dist under lambda, r_graspable under mu, r_vew under
  nu, the finger-closing penalty in the approach stage (not_lambda), finger-contact penalty,
  p_target and r_task always.
- ``linear``: the same terms, weights and scales, no gates ("Linear Summed"). The finger-closing
  penalty and r_dist carry their own distance conditions (see ``terms.py``), so they equal pghrl's;
  the variants differ where contacts exist while the hand is beyond d_grasp.
- ``task_only``: p_target + r_task (eq. 10).
- ``pghrl_soft``: weighted connections: each unmet higher condition halves a grasp term's credit
  instead of zeroing it, and lambda is replaced by the partial credit lambda_soft (1 within
  d_grasp, linear to 0 at d_grasp + soft_width): r_graspable * (1 + lambda_soft) / 2 and
  r_vew * (1 + lambda_soft) / 2 * (1 + [N(G) != 0]) / 2, written as weighted sums of gates.

- ``pghrl_off_table`` (ours, not in the paper): pghrl_squeeze whose grasp terms (r_graspable,
  r_vew) pay only while no hand geom touches the table (``mu_off_table``,
  ``nu_squeeze_off_table``). Why: under the squeeze gate, seeds still stalled at the scene's own
  physics with the hand on the table and the cube graspable, r_graspable paying
  (docs/research_log.md, 2026-12-24).

- ``pghrl_staged`` (ours, not in the paper): pghrl_off_table whose approach term is paid in full
  once the cube is graspable (r_dist|lambda plus r_dist_rest|mu: 1 under mu), so that each stage
  reached keeps the credit of the stages below. Why: r_dist peaks (-> 1 a step) with the cube's
  centre at H between the open fingers, and closing them moves the cube 1.5-4.5 cm off H
  (r_dist 0.4-0.8 in the seeds that lift); under pghrl_off_table 2 of 5 seeds stayed hovering
  there, fingers open, earning r_dist 0.998 a step and nothing else (docs/research_log.md,
  2026-12-24).

- ``pghrl_pbrs`` (ours, not in the paper): pghrl's terms and gates, but the gated approach and
  grasp terms (r_dist|lambda, r_graspable|mu, r_vew|nu) form a potential Phi and are paid as
  ``gamma * Phi(s') - Phi(s)`` (potential-based shaping, Ng et al. 1999), which leaves the optimal
  policy of the remaining terms unchanged. Why: pghrl and linear seeds stalled on a plateau
  (hand pressed on the table around the cube, all three conditions met, never lifting;
  docs/research_log.md); with shaping, holding any state earns ``(gamma - 1) * Phi``, so only
  progress pays. Episode terminations keep Phi(s') (no terminal zeroing): a bias of at most
  gamma^T * max Phi at a failure.

- ``pghrl_squeeze`` (ours, not in the paper): pghrl with r_vew under ``nu_squeeze``: the
  wrench-ellipsoid reward pays only while most of the contact force (``squeeze_min``) squeezes
  the cube (``gates.py``). Why: on the corrected scene some seeds of pghrl and linear still
  stalled with the hand pressing the cube onto the table, where lambda, mu and nu all hold and
  r_vew pays (docs/research_log.md); pressing pushes one way, so its squeeze is low.

r_task is ungated (``None``) in every variant and computed identically: its only condition, the
object being lifted, is part of the term (``RewardConfig.task_needs_lift``), not of the hierarchy.
Gating it by nu as well would make the return collapse whenever a contact flickers mid-lift and
would leave task_only with a different task term.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from pghrl_jax.rewards.config import RewardConfig
from pghrl_jax.rewards.gates import GATE_NAMES, compute_gates, stage
from pghrl_jax.rewards.terms import TERM_NAMES, compute_terms
from pghrl_jax.types import RewardInputs

F32 = jnp.float32

#: ``None`` (always), a gate name, or ``((gate_name, weight), ...)`` summed.
GateSpec = None | str | tuple[tuple[str, float], ...]
RewardFn = Callable[[RewardInputs], tuple[jax.Array, dict[str, jax.Array]]]


def _check_gate(spec: GateSpec, where: str) -> GateSpec:
    if spec is None:
        return None
    if isinstance(spec, str):
        if spec not in GATE_NAMES:
            raise ValueError(f"{where}: unknown gate {spec!r}; choose one of {GATE_NAMES}")
        return spec
    parts = tuple(tuple(p) for p in spec)
    if not parts:
        raise ValueError(f"{where}: empty gate combination")
    for part in parts:
        if len(part) != 2 or part[0] not in GATE_NAMES:
            raise ValueError(
                f"{where}: gate combination entries are (gate_name, weight) with gate_name in "
                f"{GATE_NAMES}; got {part!r}"
            )
    return tuple((name, float(w)) for name, w in parts)


@dataclasses.dataclass(frozen=True)
class RewardVariant:
    """A reward structure: which terms, with which structural weight, under which gate."""

    name: str
    terms: tuple[tuple[str, float, GateSpec], ...]
    description: str = ""
    # Terms paid as potential-based shaping (Ng et al. 1999) instead of directly: their gated sum
    # is a potential Phi(s) and the reward gets gamma * Phi(s') - Phi(s). Holding a high-Phi state
    # then earns nothing, so shaping cannot create a plateau that competes with the task.
    potential_terms: tuple[str, ...] = ()

    def __post_init__(self):
        checked, seen = [], set()
        for entry in self.terms:
            if len(entry) != 3:
                raise ValueError(
                    f"variant {self.name!r}: terms are (term, weight, gate); got {entry!r}"
                )
            term, weight, gate = entry
            if term not in TERM_NAMES:
                raise ValueError(
                    f"variant {self.name!r}: unknown term {term!r}; choose one of {TERM_NAMES}"
                )
            if term in seen:
                raise ValueError(f"variant {self.name!r}: term {term!r} listed twice")
            seen.add(term)
            checked.append((term, float(weight), _check_gate(gate, f"variant {self.name!r}")))
        object.__setattr__(self, "terms", tuple(checked))
        potential = tuple(self.potential_terms)
        missing = [t for t in potential if t not in seen]
        if missing:
            raise ValueError(
                f"variant {self.name!r}: potential terms {missing} are not among its terms"
            )
        object.__setattr__(self, "potential_terms", potential)

    @property
    def term_names(self) -> tuple[str, ...]:
        return tuple(t for t, _, _ in self.terms)


_PGHRL_TERMS = (
    ("p_target", 1.0, None),
    ("p_finger_close", 1.0, "not_lambda"),
    ("p_finger_contact", 1.0, None),
    ("r_dist", 1.0, "lambda"),
    ("r_graspable", 1.0, "mu"),
    ("r_vew", 1.0, "nu"),
    ("r_task", 1.0, None),
)

_OFF_TABLE_TERMS = tuple(
    (t, w, {"r_graspable": "mu_off_table", "r_vew": "nu_squeeze_off_table"}.get(t, g))
    for t, w, g in _PGHRL_TERMS
)

VARIANTS: dict[str, RewardVariant] = {
    v.name: v
    for v in (
        RewardVariant(
            "pghrl",
            _PGHRL_TERMS,
            "paper's logical hierarchy: r_dist|lambda, r_graspable|mu, r_vew|nu (eqs. 5-7)",
        ),
        RewardVariant(
            "linear",
            tuple((t, w, None) for t, w, _ in _PGHRL_TERMS),
            "Linear Summed baseline: pghrl's terms without gates",
        ),
        RewardVariant(
            "task_only",
            (("p_target", 1.0, None), ("r_task", 1.0, None)),
            "Task Only baseline: p_target + r_task (eq. 10)",
        ),
        RewardVariant(
            "pghrl_soft",
            (
                ("p_target", 1.0, None),
                ("p_finger_close", 1.0, "not_lambda"),
                ("p_finger_contact", 1.0, None),
                ("r_dist", 1.0, None),
                ("r_graspable", 1.0, (("always", 0.5), ("lambda_soft", 0.5))),
                (
                    "r_vew",
                    1.0,
                    (
                        ("always", 0.25),
                        ("lambda_soft", 0.25),
                        ("graspable", 0.25),
                        ("mu_soft", 0.25),
                    ),
                ),
                ("r_task", 1.0, None),
            ),
            "weighted-connection hierarchy: each unmet higher condition halves the credit",
        ),
        RewardVariant(
            "pghrl_squeeze",
            tuple((t, w, "nu_squeeze" if t == "r_vew" else g) for t, w, g in _PGHRL_TERMS),
            "pghrl with r_vew paid only while the contact forces squeeze the cube (nu_squeeze)",
        ),
        RewardVariant(
            "pghrl_off_table",
            _OFF_TABLE_TERMS,
            "pghrl_squeeze with the grasp terms paid only while the hand is off the table",
        ),
        RewardVariant(
            "pghrl_staged",
            (*_OFF_TABLE_TERMS, ("r_dist_rest", 1.0, "mu")),
            "pghrl_off_table with the approach paid in full once the cube is graspable",
        ),
        RewardVariant(
            "pghrl_pbrs",
            _PGHRL_TERMS,
            "pghrl with its gated approach and grasp terms paid as potential-based shaping",
            potential_terms=("r_dist", "r_graspable", "r_vew"),
        ),
    )
}


def get_variant(name: str) -> RewardVariant:
    """The registered variant ``name``; ValueError listing the choices otherwise."""
    try:
        return VARIANTS[name]
    except KeyError:
        raise ValueError(
            f"unknown reward variant {name!r}; choose one of: {', '.join(sorted(VARIANTS))}"
        ) from None


@struct.dataclass
class RewardParams:
    """A variant as arrays, so that one compiled program evaluates any variant (vmap over them).

    ``weight[t]`` is ``scale(t) * weight`` for the variant's terms and 0 for the others,
    ``gate[t, g]`` the weight of gate ``GATE_NAMES[g]`` in term t's gate (one-hot for a named gate,
    ``always`` for None) and ``potential[t]`` 1 where the term is paid as shaping. Leading axes
    batch variants.
    """

    weight: jax.Array  # (..., T)
    gate: jax.Array  # (..., T, G)
    potential: jax.Array  # (..., T)


def _gate_row(spec: GateSpec) -> np.ndarray:
    row = np.zeros(len(GATE_NAMES), np.float32)
    parts = (
        (("always", 1.0),) if spec is None else ((spec, 1.0),) if isinstance(spec, str) else spec
    )
    for name, w in parts:
        row[GATE_NAMES.index(name)] += w
    return row


def variant_params(
    variant: RewardVariant | str, config: RewardConfig | None = None
) -> RewardParams:
    """``variant`` (a value or a registered name) as ``RewardParams`` (numpy float32)."""
    variant = get_variant(variant) if isinstance(variant, str) else variant
    config = RewardConfig() if config is None else config
    used = {t: (w, g) for t, w, g in variant.terms}
    weight = np.zeros(len(TERM_NAMES), np.float32)
    gate = np.zeros((len(TERM_NAMES), len(GATE_NAMES)), np.float32)
    potential = np.zeros(len(TERM_NAMES), np.float32)
    for i, name in enumerate(TERM_NAMES):
        if name in used:
            w, g = used[name]
            weight[i] = config.scale(name) * w
            gate[i] = _gate_row(g)
            potential[i] = float(name in variant.potential_terms)
    return RewardParams(weight=weight, gate=gate, potential=potential)


def stack_params(params: list[RewardParams]) -> RewardParams:
    """Several variants' params along a new leading axis."""
    return jax.tree_util.tree_map(lambda *xs: np.stack(xs), *params)


def compute_reward(
    variant: RewardParams | RewardVariant | str,
    inputs: RewardInputs,
    config: RewardConfig | None = None,
) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Reward of one env step and its breakdown (float32 scalars; vmap for batches).

    ``variant`` is ``RewardParams`` (runtime data: one program for every variant), a
    ``RewardVariant`` or a registered name.

    Metrics: ``reward/<term>`` (raw) and ``reward_w/<term>`` (contribution to the reward, 0 for
    terms the variant does not use or pays as shaping) for every term, ``gate/<gate>`` for every
    gate, ``reward_w/shaping``, ``potential``, ``reward/total`` and ``stage``. The keys are the same
    for every variant, so runs compare. The grasp measures (``inputs.quality``) are the env's.
    """
    config = RewardConfig() if config is None else config
    params = variant if isinstance(variant, RewardParams) else variant_params(variant, config)
    terms = compute_terms(inputs, inputs.quality, config)
    gates = compute_gates(inputs, inputs.quality, config)
    raw = jnp.stack([jnp.asarray(terms[n], F32) for n in TERM_NAMES])
    gate_vec = jnp.stack([jnp.asarray(gates[n], F32) for n in GATE_NAMES])
    weight = jnp.asarray(params.weight, F32)
    # Elementwise, not a matmul: exact float32 on every backend (no TF32).
    gate_value = jnp.sum(jnp.asarray(params.gate, F32) * gate_vec, axis=-1)
    contribution = jnp.where(weight != 0, weight * gate_value * raw, 0.0)
    is_potential = jnp.asarray(params.potential, F32)
    potential = jnp.sum(contribution * is_potential)
    direct = contribution * (1.0 - is_potential)
    has_potential = jnp.max(is_potential)
    shaping = has_potential * (
        config.shaping_gamma * potential - jnp.asarray(inputs.prev_potential, F32)
    )
    reward = jnp.sum(direct) + shaping
    metrics: dict[str, jax.Array] = {}
    for i, name in enumerate(TERM_NAMES):
        metrics[f"reward/{name}"] = raw[i]
        metrics[f"reward_w/{name}"] = direct[i]
    metrics["reward_w/shaping"] = shaping
    metrics["potential"] = potential  # the env hands it back as the next step's prev_potential
    for i, name in enumerate(GATE_NAMES):
        metrics[f"gate/{name}"] = gate_vec[i]
    metrics["reward/total"] = reward
    metrics["stage"] = stage(gates)
    return reward, metrics


def make_reward_fn(variant_name: str, config: RewardConfig | None = None) -> RewardFn:
    """``fn(inputs) -> (reward, metrics)`` for a registered variant (its params baked in).

    The name is checked now (ValueError listing the choices), not at the first traced step.
    """
    config = RewardConfig() if config is None else config
    params = variant_params(variant_name, config)

    def reward_fn(inputs: RewardInputs) -> tuple[jax.Array, dict[str, jax.Array]]:
        return compute_reward(params, inputs, config)

    return reward_fn
