"""Pictures of a trained policy's episodes with MuJoCo's offscreen renderer: a filmstrip of one
episode (the sweep's summary) and videos of chosen evaluation episodes (experiments.play).

Needs a GL backend (MUJOCO_GL=egl on these machines); where none works, `open_renderer` raises
`RenderUnavailable` with the reason, and callers say so.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import os
from pathlib import Path

import jax
import mujoco
import numpy as np


class RenderUnavailable(RuntimeError):
    pass


class VideoWriterMissing(RuntimeError):
    pass


@dataclasses.dataclass(frozen=True)
class Trajectory:
    """One deterministic episode: ``qpos`` (T+1, nq) from the start, the target marker's mocap
    pose after each step (T, 3) / (T, 4), ``success`` after each step, ``length`` the steps the
    episode lived (an env that is done stops there)."""

    half: float
    qpos: np.ndarray
    mocap_pos: np.ndarray
    mocap_quat: np.ndarray
    success: np.ndarray
    length: int

    @property
    def final_success(self) -> bool:
        return bool(self.success[self.length - 1] > 0.5)


def _scan_episode(env, policy, actor_params, normalizer, state):
    """Steps from ``state`` for ``env.episode_length``; per step qpos, mocap, success and done."""

    def body(s, _):
        a = policy(actor_params, normalizer, s.obs[None])[0]
        s2 = env.step(s, a)
        d = s2.data
        return s2, (d.qpos, d.mocap_pos[0], d.mocap_quat[0], s2.metrics["success"], s2.done)

    _, traj = jax.lax.scan(body, state, None, length=env.episode_length)
    return state.info["cube_half"], state.data.qpos, traj


def _trajectory(half, q0, qpos, mpos, mquat, success, done) -> Trajectory:
    done_at = np.flatnonzero(np.asarray(done) > 0.5)
    length = int(done_at[0]) + 1 if done_at.size else len(done)
    return Trajectory(
        float(half),
        np.concatenate([q0[None], qpos])[: length + 1],
        mpos[:length],
        mquat[:length],
        np.asarray(success)[:length],
        length,
    )


def rollout_qpos(env, policy, actor_params, normalizer, rng):
    """qpos, mocap pose and cube half-side of one deterministic episode (single env)."""

    @jax.jit
    def run(key):
        half, q0, (qpos, mpos, mquat, success, _) = _scan_episode(
            env, policy, actor_params, normalizer, env.reset(key)
        )
        return half, q0, (qpos, mpos, mquat, success)

    half, q0, (qpos, mpos, mquat, success) = jax.device_get(run(rng))
    qpos = np.concatenate([q0[None], qpos])
    return float(half), qpos, mpos, mquat, success


def rollout_episodes(
    env, policy, actor_params, normalizer, rng, num_episodes: int, episodes: list[int]
) -> list[Trajectory]:
    """Episodes ``episodes`` of ``td3.evaluate``'s ``num_episodes`` numbered ones for ``rng`` (the
    same starts: keys split from ``rng``, ``env.reset_episode``), one agent, in one program."""
    keys = jax.random.split(rng, num_episodes)[np.asarray(episodes)]

    @jax.jit
    def run(actor_params, normalizer, keys, numbers):
        states = jax.vmap(env.reset_episode)(keys, numbers)
        episode = functools.partial(_scan_episode, env, policy, actor_params, normalizer)
        return jax.vmap(episode)(states)

    half, q0, (qpos, mpos, mquat, success, done) = jax.device_get(
        run(actor_params, normalizer, keys, np.asarray(episodes, np.int32))
    )
    return [
        _trajectory(half[i], q0[i], qpos[i], mpos[i], mquat[i], success[i], done[i])
        for i in range(len(episodes))
    ]


def open_renderer(
    mj_model: mujoco.MjModel, width: int, height: int, *, shadows: bool = True
) -> mujoco.Renderer:
    """A renderer over a copy of ``mj_model`` (the cube's size is set per episode on the copy;
    its offscreen buffer is enlarged to the frame size). ``shadows=False`` also drops
    reflections: software GL (llvmpipe) then draws a frame of this scene 6x faster."""
    m = copy.copy(mj_model)
    m.vis.global_.offwidth = max(m.vis.global_.offwidth, width)
    m.vis.global_.offheight = max(m.vis.global_.offheight, height)
    try:
        renderer = mujoco.Renderer(m, height=height, width=width)
    except Exception as exc:  # no GL context (several exception types): say why
        backend = os.environ.get("MUJOCO_GL", "(unset)")
        raise RenderUnavailable(
            f"MuJoCo offscreen rendering unavailable with MUJOCO_GL={backend} "
            f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
        ) from exc
    for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION):
        renderer.scene.flags[flag] = shadows
    return renderer


def render_frames(
    renderer: mujoco.Renderer, traj: Trajectory, indices, camera: str = "front", progress=None
) -> list[np.ndarray]:
    """RGB frames of ``traj`` at qpos indices ``indices``; ``progress`` is updated per frame."""
    m = renderer.model  # open_renderer's copy: the scene is drawn from its geom sizes
    m.geom_size[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "object")] = traj.half
    d = mujoco.MjData(m)
    images = []
    for i in indices:
        d.qpos[:] = traj.qpos[i]
        j = min(max(i - 1, 0), len(traj.mocap_pos) - 1)  # the target as after step i
        d.mocap_pos[0], d.mocap_quat[0] = traj.mocap_pos[j], traj.mocap_quat[j]
        mujoco.mj_forward(m, d)
        renderer.update_scene(d, camera=camera)
        images.append(renderer.render().copy())
        if progress is not None:
            progress.update(1)
    return images


def check_video_path(path: str | os.PathLike) -> str:
    """The writer ``write_video`` will use for ``path``; VideoWriterMissing if not installed."""
    suffix = Path(path).suffix.lower()
    if suffix == ".gif":
        return "pillow"
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise VideoWriterMissing(
                f"{path}: MP4 needs imageio-ffmpeg (pip install -e '.[video]'), or write a .gif"
            ) from None
        return "imageio-ffmpeg"
    raise ValueError(f"{path}: the video must end in .mp4 or .gif")


def write_video(frames: list[np.ndarray], path: str | os.PathLike, fps: float) -> str:
    """``frames`` (H, W, 3 uint8) as a GIF (Pillow) or MP4 (imageio-ffmpeg), by the suffix."""
    if check_video_path(path) == "pillow":
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        images[0].save(
            path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0
        )
    else:
        import imageio_ffmpeg

        h, w = frames[0].shape[:2]
        writer = imageio_ffmpeg.write_frames(str(path), (w, h), fps=fps, macro_block_size=2)
        writer.send(None)  # the generator starts ffmpeg on the first send
        for f in frames:
            writer.send(np.ascontiguousarray(f))
        writer.close()
    return str(path)


def render_filmstrip(
    env,
    policy,
    actor_params,
    normalizer,
    path,
    *,
    frames: int = 6,
    seed: int = 0,
    width: int = 320,
    height: int = 240,
    camera: str = "front",
    label: str = "",
) -> str:
    """Frames of one deterministic rollout side by side, titled with ``label`` (which run)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    half, qpos, mpos, mquat, success = rollout_qpos(
        env, policy, actor_params, normalizer, jax.random.PRNGKey(seed)
    )
    traj = Trajectory(half, qpos, mpos, mquat, success, len(success))
    renderer = open_renderer(env.mj_model, width, height)
    idx = np.linspace(0, len(qpos) - 1, frames).round().astype(int)
    try:
        images = render_frames(renderer, traj, idx, camera)
    finally:
        renderer.close()
    strip = np.concatenate(images, axis=1)
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(strip.shape[1] / 100, strip.shape[0] / 100 + 0.4), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_axes([0, 0, 1, strip.shape[0] / (strip.shape[0] + 40)])
    ax.imshow(strip)
    ax.axis("off")
    t = [f"t={i * env.config.ctrl_dt:.2f}s" for i in idx]
    run = f" ({label})" if label else ""
    fig.suptitle(
        f"{env.config.task}{run}: " + "  |  ".join(t) + f"   (success at end: {bool(success[-1])})",
        fontsize=8,
    )
    fig.savefig(path)
    return str(path)
