"""The MJCF scene: its files, its fingerprint, its archived earlier versions, and the MuJoCo model
and contact layout loaded from it.

A scene is named by its XML file and passed explicitly (`MicoGraspEnv(..., scene=...)`,
`make_env(..., scene=...)`, `load_mj_model(scene=...)`); every default is `DEFAULT_SCENE`, this
checkout's `mjcf/scene_cube.xml`. Results record the fingerprint, and `archived_scene` finds the
earlier scene a policy was trained on.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path
from xml.etree import ElementTree

import jax
import mujoco
from mujoco import mjx

from pghrl_jax.envs.contacts import ContactLayout

MJCF_DIR = Path(__file__).resolve().parents[2] / "mjcf"
SCENE_FILE = "scene_cube.xml"
DEFAULT_SCENE = MJCF_DIR / SCENE_FILE


def scene_fingerprint(scene: Path = DEFAULT_SCENE) -> str:
    """SHA-256 (16 hex digits) of the scene's MJCF files (every ``*.xml`` beside ``scene``) in
    canonical XML (C14N 2.0 without comments, whitespace-only text dropped), so editing a comment
    or the layout keeps it. Results record it, so a policy is never fine-tuned or resumed on a
    scene it was not trained on (a moved site changes what its observations mean)."""
    h = hashlib.sha256()
    for path in sorted(Path(scene).parent.glob("*.xml")):
        canonical = ElementTree.canonicalize(from_file=str(path), strip_text=True)
        h.update(path.name.encode() + b"\0" + canonical.encode())
    return h.hexdigest()[:16]


def archived_scene(sha256: str, mjcf_dir: Path = MJCF_DIR) -> Path | None:
    """The scene file of an earlier scene by its fingerprint
    (``<mjcf_dir>/archive/<sha256>/scene_cube.xml``, kept so policies trained on it still play
    there), or None if there is none."""
    path = Path(mjcf_dir) / "archive" / sha256 / SCENE_FILE
    return path if path.is_file() else None


def load_mj_model(sim_dt: float = 0.01, scene: Path = DEFAULT_SCENE) -> mujoco.MjModel:
    """The compiled MuJoCo model of ``scene``, with ``sim_dt`` as its timestep."""
    path = Path(scene)
    if not path.exists():
        raise FileNotFoundError(f"MJCF scene not found at {path}")
    m = mujoco.MjModel.from_xml_path(str(path))
    m.opt.timestep = sim_dt
    return m


@functools.lru_cache(maxsize=8)
def contact_layout(scene: Path, sim_dt: float) -> ContactLayout:
    """The slot layout depends only on the scene file, so every env of one process shares it."""
    m = load_mj_model(sim_dt, scene)
    return ContactLayout.from_model(m, mjx.put_model(m, impl="jax", device=jax.local_devices()[0]))
