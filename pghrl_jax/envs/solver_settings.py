"""Solver and contact settings over the MJCF's, applied at run time to the MuJoCo model that both
engines (MJX and MuJoCo's C engine) are built from: what `experiments.studies.engine_agreement`
varies.

`SolverSettings()` (every field None) is the MJCF's settings unchanged. Contact fields change the
hand-object `<pair>`s only (every collision in the scene is an explicit pair, so geom-level values
never reach a contact). `env_with_settings` builds a MICO env on the changed model.
"""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import jax
import mujoco
import numpy as np
from mujoco import mjx

from pghrl_jax.envs.contacts import FINGER_GEOMS, ContactLayout, hand_piece
from pghrl_jax.envs.episode_model import hand_object_pairs
from pghrl_jax.envs.mico import FINGER_JOINTS
from pghrl_jax.envs.scene import DEFAULT_SCENE

CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}
SOLVERS = {"Newton": mujoco.mjtSolver.mjSOL_NEWTON, "CG": mujoco.mjtSolver.mjSOL_CG}


@dataclasses.dataclass(frozen=True)
class SolverSettings:
    """Overrides of the scene's solver and contact settings; None keeps the MJCF's value."""

    solver: str | None = None  # "Newton" or "CG"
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
    # "capsule": each finger segment as one capsule; "box": a capsule as the box of its extent
    finger_shape: str | None = None
    # n >= 2: each finger segment as n spheres of its radius spaced evenly along it
    finger_spheres: int | None = None
    finger_armature: float | None = None  # kg m^2, the finger joints' (the MJCF's 0.02)
    # MJX only: its solver sees the deepest this many contacts (`EnvConfig.max_contacts`)
    max_contacts: int | None = None

    def __post_init__(self):
        if self.solver is not None and self.solver not in SOLVERS:
            raise ValueError(
                f"SolverSettings.solver: {self.solver!r}; choose one of {tuple(SOLVERS)}"
            )
        _check_positive_int(self, "iterations")
        _check_positive_int(self, "ls_iterations")
        if self.cone is not None and self.cone not in CONES:
            raise ValueError(f"SolverSettings.cone: {self.cone!r}; choose one of {tuple(CONES)}")
        if self.impratio is not None and not self.impratio >= 1.0:
            raise ValueError(f"SolverSettings.impratio must be >= 1, got {self.impratio}")
        if self.hand_condim is not None and self.hand_condim not in (3, 4, 6):
            raise ValueError(
                f"SolverSettings.hand_condim must be 3, 4 or 6, got {self.hand_condim}"
            )
        _check_positive_int(self, "max_contacts")
        if self.finger_armature is not None and not self.finger_armature > 0:
            raise ValueError(
                f"SolverSettings.finger_armature must be > 0, got {self.finger_armature}"
            )
        _check_tuple(self, "hand_friction", 5, lo=0.0)
        _check_tuple(self, "hand_solref", 2)
        _check_tuple(self, "hand_solimp", 5)
        if self.hand_margin is not None and not 0.0 <= self.hand_margin < 0.01:
            raise ValueError(
                f"SolverSettings.hand_margin must be in [0, 0.01) m, got {self.hand_margin}"
            )
        if self.finger_shape not in (None, "capsule", "box"):
            raise ValueError(
                f"SolverSettings.finger_shape: {self.finger_shape!r}; choose 'capsule' or 'box'"
            )
        if self.finger_spheres is not None:
            if not isinstance(self.finger_spheres, int) or self.finger_spheres < 2:
                raise ValueError(
                    "SolverSettings.finger_spheres must be an int >= 2, "
                    f"got {self.finger_spheres!r}"
                )
            if self.finger_shape is not None:
                raise ValueError(
                    "SolverSettings: finger_shape and finger_spheres exclude each other"
                )

    def changes(self) -> dict:
        """The fields set (not None): what a results file records."""
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}

    def apply(self, m: mujoco.MjModel, scene: Path = DEFAULT_SCENE) -> mujoco.MjModel:
        """A copy of ``m`` with these settings; ``m`` itself is left as it was. A finger refit
        rebuilds the model from ``scene``, the MJCF ``m`` was loaded from."""
        if self.finger_spheres or self.finger_shape is not None:  # "box" starts from capsules
            shape = "spheres" if self.finger_spheres else "capsule"
            m = _fingers_refit(m, shape, self.finger_spheres or 1, scene)
        else:
            m = copy.deepcopy(m)
        opt = m.opt
        if self.solver is not None:
            opt.solver = SOLVERS[self.solver]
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
        if self.finger_armature is not None:
            m.dof_armature[_finger_dofs(m)] = self.finger_armature
        return m


def _finger_dofs(m: mujoco.MjModel) -> np.ndarray:
    """The dof of each finger's hinge (the env's ``FINGER_JOINTS``)."""
    return m.jnt_dofadr[[m.joint(name).id for name in FINGER_JOINTS]]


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


PAIR_FIELDS = ("condim", "friction", "solref", "solreffriction", "solimp", "margin", "gap")


def _segment_geoms(spec: mujoco.MjSpec, name: str) -> list:
    """The collision geoms of finger segment ``name``: ``<name>`` and any ``<name>_<k>``, by k."""
    found = {hand_piece(g.name): g for g in spec.geoms}  # None: not a hand geom
    return [found[p] for p in sorted(p for p in found if p and p[0] == name)]


def _segment(geoms: list) -> tuple[np.ndarray, np.ndarray, float]:
    """(start, end, radius) of a segment: its capsule's fromto, or its first and last spheres."""
    first, last = geoms[0], geoms[-1]
    capsule = first.type == mujoco.mjtGeom.mjGEOM_CAPSULE and not np.isnan(first.fromto[0])
    if len(geoms) == 1 and capsule:
        return np.array(first.fromto[:3]), np.array(first.fromto[3:]), float(first.size[0])
    if any(g.type != mujoco.mjtGeom.mjGEOM_SPHERE for g in geoms) or len(geoms) < 2:
        raise ValueError(
            f"finger segment {first.name}: expected one capsule (fromto) or >= 2 spheres"
        )
    return np.array(first.pos), np.array(last.pos), float(first.size[0])


def _fingers_refit(m: mujoco.MjModel, shape: str, n: int, scene: Path) -> mujoco.MjModel:
    """The scene with each finger segment rebuilt over the same segment and radius: as one
    capsule (``shape="capsule"``, named ``<name>``) or as ``n`` spheres spaced evenly from its
    start (``<name>``) to its tip (``<name>_1`` .. ``<name>_<n-1>``). Why spheres: a sphere-box
    contact is one point that MJX and the C engine compute alike, where their capsule-box
    colliders differ. Every piece collides with the cube (copies of the segment's cube pair); the
    table and finger-finger pairs take the tip piece. ContactLayout reads every sphere as its
    segment's hand geom. Rebuilt from the MJCF ``scene`` (a compiled model cannot gain geoms), with
    ``m``'s timestep; the bodies' masses are the MJCF's explicit inertials, so nothing else
    changes."""
    spec = mujoco.MjSpec.from_file(str(scene))
    pieces, tips, old = {}, {}, {}
    for name in FINGER_GEOMS:
        geoms = _segment_geoms(spec, name)
        if not geoms:
            raise ValueError(f"the scene has no finger geom {name}")
        start, end, r = _segment(geoms)
        first = geoms[0]
        keep = dict(group=first.group, friction=np.array(first.friction), rgba=np.array(first.rgba))
        old.update({g.name: name for g in geoms})
        pieces[name] = (first.parent, start, end, r, keep)
        for g in geoms:
            spec.delete(g)
    pairs = []
    for p in list(spec.pairs):
        names = (p.geomname1, p.geomname2)
        if any(x in old for x in names):
            fields = {f: copy.copy(getattr(p, f)) for f in PAIR_FIELDS}  # arrays: not the spec's
            pairs.append({"name": p.name, "geoms": [old.get(x, x) for x in names], **fields})
            spec.delete(p)
    for name, (body, start, end, r, keep) in pieces.items():
        if shape == "capsule":
            body.add_geom(
                name=name,
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                fromto=[*start, *end],
                size=[r, 0, 0],
                contype=0,
                conaffinity=0,
                **keep,
            )
            tips[name] = [name]
            continue
        names = [name] + [f"{name}_{k}" for k in range(1, n)]
        for k, piece in enumerate(names):
            body.add_geom(
                name=piece,
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                pos=start + (end - start) * k / (n - 1),
                size=[r, 0, 0],
                contype=0,
                conaffinity=0,
                **keep,
            )
        tips[name] = names
    seen = set()
    for pair in pairs:
        key = tuple(pair["geoms"])
        if key in seen:  # the segment's pieces all copied one pair
            continue
        seen.add(key)
        fields = {f: pair[f] for f in PAIR_FIELDS}
        if "object" in key:
            finger = next(x for x in key if x in pieces)
            for k, piece in enumerate(tips[finger]):
                g1, g2 = (piece if x == finger else x for x in key)
                spec.add_pair(
                    name=pair["name"] if k == 0 else f"{pair['name']}_{k}",
                    geomname1=g1,
                    geomname2=g2,
                    **fields,
                )
        else:
            g1, g2 = (tips[x][-1] if x in pieces else x for x in key)
            spec.add_pair(name=pair["name"], geomname1=g1, geomname2=g2, **fields)
    out = spec.compile()
    out.opt.timestep = m.opt.timestep
    return out


def env_with_settings(env, settings: SolverSettings):
    """A copy of the MICO env ``env`` whose MuJoCo and MJX models carry ``settings``, with the
    contact layout and empty data rebuilt from them (condim and cone change the constraint rows)
    and its MJX contacts capped at ``settings.max_contacts`` where set.
    Why a copy: the env takes no solver settings of its own; ``env`` itself (maybe cached and
    shared by compiled programs) is left as it was."""
    out = copy.copy(env)
    out.mj_model = settings.apply(env.mj_model, env.scene)
    device = jax.local_devices()[0]  # this process's, as MicoGraspEnv places its own
    out.mjx_model = mjx.put_model(out.mj_model, impl="jax", device=device)
    out.contacts = ContactLayout.from_model(out.mj_model, out.mjx_model)
    out._data0 = mjx.make_data(out.mjx_model, device=device)
    if settings.max_contacts is not None:
        out.config = dataclasses.replace(env.config, max_contacts=settings.max_contacts)
    out._cap = out.contact_cap()
    # Geoms and pairs may have been added: the cube's geom id and its hand pairs, looked up again.
    spec = env.episode_spec
    out.episode_spec = dataclasses.replace(
        spec,
        cube_geom=mujoco.mj_name2id(out.mj_model, mujoco.mjtObj.mjOBJ_GEOM, "object"),
        hand_pairs=None if spec.hand_pairs is None else hand_object_pairs(out.mj_model),
    )
    return out


def _check_positive_int(s: SolverSettings, name: str) -> None:
    value = getattr(s, name)
    if value is not None and (not isinstance(value, int) or value < 1):
        raise ValueError(f"SolverSettings.{name} must be an int >= 1, got {value!r}")


def _check_tuple(s: SolverSettings, name: str, size: int, lo: float | None = None) -> None:
    value = getattr(s, name)
    if value is None:
        return
    if len(value) != size or (lo is not None and min(value) < lo):
        raise ValueError(
            f"SolverSettings.{name} needs {size} values"
            + (f" >= {lo}" if lo is not None else "")
            + f", got {value!r}"
        )
