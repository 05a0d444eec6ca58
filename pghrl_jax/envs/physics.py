"""Solver and contact settings over the MJCF's, applied at run time to the MuJoCo model that both
engines (MJX and MuJoCo's C engine) are built from: what `benchmarks.engine_agreement` varies.

`PhysicsSettings()` (every field None) is the MJCF's physics unchanged. Contact fields change the
hand-object `<pair>`s only (every collision in the scene is an explicit pair, so geom-level values
never reach a contact). `env_with_physics` builds a MICO env on the changed model.
"""

from __future__ import annotations

import copy
import dataclasses

import mujoco
import numpy as np
from mujoco import mjx

from pghrl_jax.envs.contacts import FINGER_GEOMS, ContactLayout

CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}


@dataclasses.dataclass(frozen=True)
class PhysicsSettings:
    """Overrides of the scene's physics; None keeps the MJCF's value."""

    iterations: int | None = None  # solver iterations
    ls_iterations: int | None = None  # line-search iterations
    cone: str | None = None  # "pyramidal" or "elliptic"
    impratio: float | None = None  # frictional-to-normal impedance ratio
    islands: bool | None = None  # C engine's island solver (MJX has none): False disables it
    hand_condim: int | None = None  # 3, 4 or 6
    hand_friction: tuple[float, ...] | None = None  # 5 values: slide, slide, spin, roll, roll
    hand_solref: tuple[float, float] | None = None  # (timeconst, dampratio)
    hand_solimp: tuple[float, ...] | None = None  # 5 values: dmin, dmax, width, midpoint, power
    hand_margin: float | None = None  # m; the constraint acts from this distance on
    finger_shape: str | None = None  # "capsule" (the MJCF's) or "box" (the capsule's extent)
    # n >= 2: each finger capsule as n spheres of its radius spaced evenly along its segment
    finger_spheres: int | None = None

    def __post_init__(self):
        _check_positive_int(self, "iterations")
        _check_positive_int(self, "ls_iterations")
        if self.cone is not None and self.cone not in CONES:
            raise ValueError(f"PhysicsSettings.cone: {self.cone!r}; choose one of {tuple(CONES)}")
        if self.impratio is not None and not self.impratio >= 1.0:
            raise ValueError(f"PhysicsSettings.impratio must be >= 1, got {self.impratio}")
        if self.hand_condim is not None and self.hand_condim not in (3, 4, 6):
            raise ValueError(
                f"PhysicsSettings.hand_condim must be 3, 4 or 6, got {self.hand_condim}"
            )
        _check_tuple(self, "hand_friction", 5, lo=0.0)
        _check_tuple(self, "hand_solref", 2)
        _check_tuple(self, "hand_solimp", 5)
        if self.hand_margin is not None and not 0.0 <= self.hand_margin < 0.01:
            raise ValueError(
                f"PhysicsSettings.hand_margin must be in [0, 0.01) m, got {self.hand_margin}"
            )
        if self.finger_shape not in (None, "capsule", "box"):
            raise ValueError(
                f"PhysicsSettings.finger_shape: {self.finger_shape!r}; choose 'capsule' or 'box'"
            )
        if self.finger_spheres is not None:
            if not isinstance(self.finger_spheres, int) or self.finger_spheres < 2:
                raise ValueError(
                    f"PhysicsSettings.finger_spheres must be an int >= 2, got {self.finger_spheres!r}"
                )
            if self.finger_shape == "box":
                raise ValueError("PhysicsSettings: finger_shape='box' and finger_spheres exclude each other")

    def changes(self) -> dict:
        """The fields set (not None): what a results file records."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}

    def apply(self, m: mujoco.MjModel) -> mujoco.MjModel:
        """A copy of ``m`` with these settings; ``m`` itself is left as it was."""
        m = _fingers_as_spheres(m, self.finger_spheres) if self.finger_spheres else copy.deepcopy(m)
        opt = m.opt
        if self.iterations is not None:
            opt.iterations = self.iterations
        if self.ls_iterations is not None:
            opt.ls_iterations = self.ls_iterations
        if self.cone is not None:
            opt.cone = CONES[self.cone]
        if self.impratio is not None:
            opt.impratio = self.impratio
        if self.islands is not None:
            flag = int(mujoco.mjtDisableBit.mjDSBL_ISLAND)
            opt.disableflags = (opt.disableflags & ~flag) | (0 if self.islands else flag)
        from pghrl_jax.envs.mico import hand_object_pairs  # here: mico may take these settings

        pairs = hand_object_pairs(m)
        for name, value in (
            ("pair_dim", self.hand_condim),
            ("pair_friction", self.hand_friction),
            ("pair_solref", self.hand_solref),
            ("pair_solimp", self.hand_solimp),
            ("pair_margin", self.hand_margin),
        ):
            if value is not None:
                getattr(m, name)[pairs] = value
        if self.finger_shape == "box":
            _fingers_as_boxes(m)
        return m


def _fingers_as_boxes(m: mujoco.MjModel) -> None:
    """Each finger capsule (radius r, half-length h along its z) as the box of its extent,
    (r, r, h + r): its faces where the capsule's sides were, so both engines' box colliders
    replace their capsule-box ones. Masses and inertias are the compiled ones, unchanged."""
    for name in FINGER_GEOMS:
        g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, name)
        if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_CAPSULE:
            raise ValueError(
                f"finger geom {name} is not a capsule: finger_shape='box' expects capsules"
            )
        r, h = m.geom_size[g][:2]
        m.geom_type[g] = mujoco.mjtGeom.mjGEOM_BOX
        m.geom_size[g] = (r, r, h + r)
        m.geom_rbound[g] = float(np.linalg.norm(m.geom_size[g]))  # the pair's bounding-sphere test
        m.geom_aabb[g] = (0.0, 0.0, 0.0, r, r, h + r)


def _fingers_as_spheres(m: mujoco.MjModel, n: int) -> mujoco.MjModel:
    """The scene with each finger capsule as ``n`` spheres of its radius spaced evenly from its
    segment's start (named ``<name>``) to its end (``<name>_1`` .. ``<name>_<n-1>``). Why: a
    sphere-box contact is one point that MJX and the C engine compute alike, where their
    capsule-box colliders differ. Every sphere collides with the cube (a copy of the capsule's
    pair); the table and finger-finger pairs take the tip-side sphere only (what touches there).
    ContactLayout reads every sphere as its capsule's hand geom. Rebuilt from the MJCF (a compiled
    model cannot gain geoms), with ``m``'s timestep; masses are the MJCF's explicit inertials."""
    from pghrl_jax.envs.mico import scene_path  # here: mico may take these settings

    spec = mujoco.MjSpec.from_file(str(scene_path()))
    for name in FINGER_GEOMS:
        g = spec.geom(name)
        if g.type != mujoco.mjtGeom.mjGEOM_CAPSULE:
            raise ValueError(
                f"finger geom {name} is not a capsule: finger_spheres expects capsules"
            )
        start, end, r = np.array(g.fromto[:3]), np.array(g.fromto[3:]), g.size[0]
        g.type, g.fromto, g.pos, g.size = (
            mujoco.mjtGeom.mjGEOM_SPHERE,
            np.full(6, np.nan),
            start,
            [r, 0, 0],
        )
        for k in range(1, n):
            g.parent.add_geom(
                name=f"{name}_{k}",
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                pos=start + (end - start) * k / (n - 1),
                size=[r, 0, 0],
                contype=0,
                conaffinity=0,
                group=g.group,
                friction=g.friction,
                rgba=g.rgba,
            )
    tip = {name: f"{name}_{n - 1}" for name in FINGER_GEOMS}
    for p in list(spec.pairs):
        names = (p.geomname1, p.geomname2)
        if "object" not in names:  # table and finger-finger: the tip-side sphere
            p.geomname1, p.geomname2 = (tip.get(x, x) for x in names)
            continue
        finger = next((x for x in names if x in FINGER_GEOMS), None)
        for k in range(1, n if finger else 1):
            g1, g2 = (f"{x}_{k}" if x == finger else x for x in names)
            spec.add_pair(
                name=f"{p.name}_{k}",
                geomname1=g1,
                geomname2=g2,
                condim=p.condim,
                friction=p.friction,
                solref=p.solref,
                solreffriction=p.solreffriction,
                solimp=p.solimp,
                margin=p.margin,
                gap=p.gap,
            )
    out = spec.compile()
    out.opt.timestep = m.opt.timestep
    return out


def env_with_physics(env, settings: PhysicsSettings):
    """A copy of the MICO env ``env`` whose MuJoCo and MJX models carry ``settings``, with the
    contact layout and empty data rebuilt from them (condim and cone change the constraint rows).
    Why a copy: the env takes no physics config yet; ``env`` itself (maybe cached and shared by
    compiled programs) is left as it was."""
    out = copy.copy(env)
    out.mj_model = settings.apply(env.mj_model)
    out.mjx_model = mjx.put_model(out.mj_model, impl="jax")
    out.contacts = ContactLayout.from_model(out.mj_model, out.mjx_model)
    out._data0 = mjx.make_data(out.mjx_model)
    out._obj_geom = mujoco.mj_name2id(
        out.mj_model, mujoco.mjtObj.mjOBJ_GEOM, "object"
    )  # geoms added
    return out


def _check_positive_int(s: PhysicsSettings, name: str) -> None:
    value = getattr(s, name)
    if value is not None and (not isinstance(value, int) or value < 1):
        raise ValueError(f"PhysicsSettings.{name} must be an int >= 1, got {value!r}")


def _check_tuple(s: PhysicsSettings, name: str, size: int, lo: float | None = None) -> None:
    value = getattr(s, name)
    if value is None:
        return
    if len(value) != size or (lo is not None and min(value) < lo):
        raise ValueError(
            f"PhysicsSettings.{name} needs {size} values"
            + (f" >= {lo}" if lo is not None else "")
            + f", got {value!r}"
        )
