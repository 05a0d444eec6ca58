"""The per-episode model of the MICO env: which mjx.Model fields an episode sets, their values, and
the physics scales (``info["physics"]``) that randomise them.

Every episode re-sizes the cube (mass and inertia kept at constant density, its invweight0 scaled
to match) and, where the config scales physics, multiplies the hand-cube sliding friction, the
servos' kp and the actuated joints' damping. `episode_model_fields` computes them, for MJX
(`MicoGraspEnv.model_for`) and for MuJoCo's C engine (`envs.mujoco_engine`) alike.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from pghrl_jax.envs.config import EnvConfig

# The mjx.Model fields `episode_model_fields` sets per episode: whatever steps the physics
# (MJX, or MuJoCo's C engine in evaluation) must take exactly these from the episode's model.
EPISODE_MODEL_FIELDS = (
    "geom_size",
    "geom_rbound",
    "body_mass",
    "body_subtreemass",
    "body_inertia",
    "body_invweight0",
    "pair_friction",
    "actuator_gainprm",
    "actuator_biasprm",
    "dof_damping",
)

# An episode's physics scales (info["physics"]); 1 = the scene's own value.
NOMINAL_PHYSICS = {"friction": 1.0, "mass": 1.0, "gain": 1.0, "damping": 1.0}


def hand_object_pairs(m: mujoco.MjModel) -> np.ndarray:
    """Ids of the contact <pair>s of the cube with a hand geom (all but the table's): the
    contacts whose friction ``friction_scale_range`` scales. MJX reads pair contacts' friction
    from ``pair_friction``, so the cube must collide through <pair>s only."""
    obj = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "object")
    table = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "table")
    if m.geom_contype[obj] or m.geom_conaffinity[obj]:
        raise ValueError(
            "the cube geom collides outside <pair>s (contype/conaffinity != 0): "
            "those contacts' geom_friction would escape the friction scale"
        )
    g1, g2 = m.pair_geom1, m.pair_geom2
    ids = np.flatnonzero(((g1 == obj) | (g2 == obj)) & (g1 != table) & (g2 != table))
    if ids.size == 0:
        raise ValueError("the scene declares no hand-cube <pair>s: nothing to scale friction on")
    return ids


@dataclasses.dataclass(frozen=True)
class EpisodeModelSpec:
    """What `episode_model_fields` changes in a model and the nominal values it scales from."""

    cube_geom: int
    cube_body: int
    cube_side: float  # m, the nominal side (EnvConfig.cube_side)
    cube_mass: float  # kg at cube_side
    cube_invweight0: jax.Array  # (2,) float32: the scene's body_invweight0 of the cube
    drive_dofs: np.ndarray  # the actuated joints' dofs (damping scale)
    hand_pairs: np.ndarray | None  # `hand_object_pairs` (friction scale); None: not scaled

    @property
    def scales_physics(self) -> bool:
        return self.hand_pairs is not None

    @classmethod
    def from_model(
        cls, m: mujoco.MjModel, config: EnvConfig, drive_dofs: np.ndarray
    ) -> EpisodeModelSpec:
        body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
        return cls(
            cube_geom=mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "object"),
            cube_body=body,
            cube_side=config.cube_side,
            cube_mass=config.cube_mass,
            cube_invweight0=jnp.asarray(m.body_invweight0[body], jnp.float32),
            drive_dofs=np.asarray(drive_dofs),
            hand_pairs=hand_object_pairs(m) if config.scales_physics else None,
        )


def episode_model_fields(mx: mjx.Model, spec: EpisodeModelSpec, info: dict) -> dict:
    """The values of ``EPISODE_MODEL_FIELDS`` in the episode of ``info`` (a `reset`'s, or just
    ``{"cube_half": ...}``: nominal physics), from the scene's model ``mx``: the cube's size,
    mass and inertia (all kept consistent) and, where ``spec`` scales physics, the scales of
    ``info["physics"]``. Fields it leaves alone come back as ``mx`` holds them."""
    cube_half = info["cube_half"]
    side = 2.0 * cube_half
    scale = side / spec.cube_side
    mass = spec.cube_mass * scale**3
    phys = info.get("physics", NOMINAL_PHYSICS)
    # Unscaled: mass untouched, since even a product with 1 moves XLA's fused arithmetic by an ulp.
    if spec.scales_physics:
        mass = mass * phys["mass"]
    inertia = mass * side**2 / 6.0
    inertia0 = spec.cube_mass * spec.cube_side**2 / 6.0
    g, b = spec.cube_geom, spec.cube_body
    invw = spec.cube_invweight0 * jnp.array([spec.cube_mass / mass, inertia0 / inertia])
    fields = {
        "geom_size": mx.geom_size.at[g].set(jnp.full(3, cube_half)),
        "geom_rbound": mx.geom_rbound.at[g].set(cube_half * jnp.sqrt(3.0)),
        "body_mass": mx.body_mass.at[b].set(mass),
        "body_subtreemass": mx.body_subtreemass.at[b].set(mass),
        "body_inertia": mx.body_inertia.at[b].set(jnp.full(3, inertia)),
        "body_invweight0": mx.body_invweight0.at[b].set(invw),
        "pair_friction": mx.pair_friction,
        "actuator_gainprm": mx.actuator_gainprm,
        "actuator_biasprm": mx.actuator_biasprm,
        "dof_damping": mx.dof_damping,
    }
    if spec.scales_physics:
        # Columns 0-1 of pair_friction are the two sliding coefficients (torsion, rolling kept).
        # Every actuator is a position servo: kp in gain[0], -kp in bias[1] (kv in bias[2] kept).
        pairs = spec.hand_pairs
        fields.update(
            pair_friction=mx.pair_friction.at[pairs, :2].multiply(phys["friction"]),
            actuator_gainprm=mx.actuator_gainprm.at[:, 0].multiply(phys["gain"]),
            actuator_biasprm=mx.actuator_biasprm.at[:, 1].multiply(phys["gain"]),
            dof_damping=mx.dof_damping.at[spec.drive_dofs].multiply(phys["damping"]),
        )
    return fields


def sample_physics(
    config: EnvConfig,
    rng: jax.Array,
    level: jax.Array | None = None,
    episode: jax.Array | None = None,
) -> dict:
    """An episode's physics scales (``NOMINAL_PHYSICS``' keys): the fixed value if set, else
    U(range); a range (v, v) draws nothing, so the default program draws nothing. ``level``
    (the curriculum's, in [0, 1]) shrinks each range towards 1: U(1 + level (lo - 1), ...).
    With ``physics_conditions``, friction and mass are the pair of numbered ``episode`` (mod
    their number), or of a uniform draw for an unnumbered one."""
    c = config

    def draw(i: int, value_range: tuple[float, float], fixed: float | None = None):
        lo, hi = (fixed, fixed) if fixed is not None else value_range
        if lo == hi:
            return jnp.asarray(lo, jnp.float32)
        key = jax.random.fold_in(rng, i)
        u = jax.random.uniform(key, (), minval=lo, maxval=hi)
        return u if level is None else 1.0 + level * (u - 1.0)

    drawn = {
        "friction": draw(0, c.friction_scale_range, c.fixed_friction_scale),
        "mass": draw(1, c.mass_scale_range, c.fixed_mass_scale),
        "gain": draw(2, c.actuator_gain_scale_range),
        "damping": draw(3, c.joint_damping_scale_range),
    }
    if c.physics_conditions is not None:
        table = jnp.asarray(c.physics_conditions, jnp.float32)  # (n, 2): friction, mass
        n = table.shape[0]
        if episode is None:
            index = jax.random.randint(jax.random.fold_in(rng, 4), (), 0, n)
        else:
            index = jnp.asarray(episode) % n
        drawn.update(friction=table[index, 0], mass=table[index, 1])
    return drawn


def episode_physics(config: EnvConfig, physics: dict | None) -> dict:
    """The scales an episode stores (``info["physics"]``), float32: ``NOMINAL_PHYSICS`` updated
    by ``physics``; refused where the config scales nothing."""
    given = {} if physics is None else physics
    unknown = sorted(set(given) - set(NOMINAL_PHYSICS))
    if unknown:
        raise ValueError(f"physics: unknown scales {unknown}; known: {sorted(NOMINAL_PHYSICS)}")
    if given and not config.scales_physics:
        raise ValueError(
            "physics given, but this env's config scales none (its model_for "
            "keeps the scene's): set a *_scale_range or fixed_*_scale"
        )
    return {k: jnp.asarray(given.get(k, v), jnp.float32) for k, v in NOMINAL_PHYSICS.items()}
