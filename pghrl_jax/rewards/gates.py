"""Gates (the paper's hierarchy, eqs. 5-7, plus soft versions) and the task stage.

Hard gates are 0/1 floats:

- ``lambda = [d < d_grasp]`` (eq. 5, pre-grasp preparation),
- ``mu = lambda * [N(G) != 0]`` (eq. 6, being graspable),
- ``nu = lambda * mu * [Q_vew > 0]`` (eq. 7, contact forces to grasp). ``Q_vew > 0`` uses the
  rank-thresholded volume of ``grasp_quality``, so float32 noise on collinear contacts cannot open
  it.

Note what physics already implies: two or more contacts always give N(G) != 0, and Q_vew > 0
implies N(G) != 0, so mu = lambda * [>= 2 contacts] and nu = lambda * [rank G = 6]. The gates
differ from an ungated sum mainly through lambda.

Soft gates (for "weighted connection" hierarchies, paper II.D) give partial credit in [0, 1]:

- ``lambda_soft = clip((d_grasp + soft_width - d) / soft_width, 0, 1)``: 1 wherever lambda is 1,
  falling linearly to 0 at d_grasp + soft_width (7 cm by default), so a soft hierarchy pays
  exactly the hard credit where the hard condition holds and extends it outwards,
- ``mu_soft = lambda_soft * [N(G) != 0]``.

Ours, not in the paper: ``nu_squeeze = nu * [squeeze >= squeeze_min]``, where ``squeeze`` is
``grasp_quality.squeeze_ratio`` (the share of the contact force that cancels out instead of
pushing the object). nu is named "contact forces to grasp", but Q_vew > 0 holds for a hand
pressing the cube onto the table as well as for one holding it; the squeeze tells them apart.

Ours too: ``mu_off_table`` and ``nu_squeeze_off_table``, the same while no hand geom touches the
table (``ContactSummary.hand_table``): a cube held between fingers and table is not yet grasped.

Also ``always`` (1), ``not_lambda`` (1 - lambda, the approach stage), ``graspable`` ([N(G) != 0]
alone) and ``lifted``.

Stage (a metric; no reward reads it): 1 approaching, 2 grasping (lambda), 3 lifting
(mu and lifted: held by at least two contacts, within the pre-grasp distance, off the table).
So ``stage = 1 + lambda + mu * lifted``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from pghrl_jax.grasp_quality import GraspQuality, squeeze_ratio
from pghrl_jax.rewards.config import RewardConfig
from pghrl_jax.types import RewardInputs

F32 = jnp.float32

GATE_NAMES: tuple[str, ...] = (
    "always",
    "lambda",
    "mu",
    "nu",
    "not_lambda",
    "graspable",
    "lifted",
    "lambda_soft",
    "mu_soft",
    "nu_squeeze",
    "mu_off_table",
    "nu_squeeze_off_table",
)


def compute_gates(
    inputs: RewardInputs, quality: GraspQuality, config: RewardConfig
) -> dict[str, jax.Array]:
    """Every gate, keyed by ``GATE_NAMES``, float32 scalars in [0, 1]."""
    dist = jnp.asarray(inputs.dist_obj_hand, F32)
    graspable = jnp.asarray(quality.graspable, F32)
    lam = (dist < config.d_grasp).astype(F32)
    mu = lam * graspable
    nu = lam * mu * (quality.q_vew > 0).astype(F32)
    lam_soft = jnp.clip((config.d_grasp + config.soft_width - dist) / config.soft_width, 0.0, 1.0)
    c = inputs.contacts
    squeeze = squeeze_ratio(c.frame, c.force, c.active)
    nu_squeeze = nu * (squeeze >= config.squeeze_min).astype(F32)
    off_table = 1.0 - jnp.asarray(c.hand_table, F32)
    return {
        "always": jnp.ones((), F32),
        "lambda": lam,
        "mu": mu,
        "nu": nu,
        "not_lambda": 1.0 - lam,
        "graspable": graspable,
        "lifted": jnp.asarray(inputs.lifted, F32),
        "lambda_soft": lam_soft,
        "mu_soft": lam_soft * graspable,
        "nu_squeeze": nu_squeeze,
        "mu_off_table": mu * off_table,
        "nu_squeeze_off_table": nu_squeeze * off_table,
    }


def stage(gates: dict[str, jax.Array]) -> jax.Array:
    """1 approaching, 2 grasping, 3 lifting (float32)."""
    return 1.0 + gates["lambda"] + gates["mu"] * gates["lifted"]
