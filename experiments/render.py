"""A filmstrip of one episode of a trained policy, rendered with MuJoCo's offscreen renderer.

Needs a GL backend (MUJOCO_GL=egl on these machines); where none works, `render_filmstrip`
raises `RenderUnavailable` with the reason, and the sweep says so and goes on.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np


class RenderUnavailable(RuntimeError):
    pass


def rollout_qpos(env, policy, actor_params, normalizer, rng):
    """qpos, mocap pose and cube half-side of one deterministic episode (single env)."""

    @jax.jit
    def run(key):
        state = env.reset(key)

        def body(s, _):
            a = policy(actor_params, normalizer, s.obs[None])[0]
            s2 = env.step(s, a)
            return s2, (s2.data.qpos, s2.data.mocap_pos[0], s2.data.mocap_quat[0], s2.metrics["success"])

        _, traj = jax.lax.scan(body, state, None, length=env.episode_length)
        return state.info["cube_half"], state.data.qpos, traj

    half, q0, (qpos, mpos, mquat, success) = jax.device_get(run(rng))
    qpos = np.concatenate([q0[None], qpos])
    return float(half), qpos, mpos, mquat, success


def render_filmstrip(env, policy, actor_params, normalizer, path, *, frames: int = 6,
                     seed: int = 0, width: int = 320, height: int = 240, camera: str = "front",
                     label: str = "") -> str:
    """Frames of one deterministic rollout, side by side, titled with ``label`` (which run it is)."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    half, qpos, mpos, mquat, success = rollout_qpos(env, policy, actor_params, normalizer, jax.random.PRNGKey(seed))
    m = env.mj_model
    g = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "object")
    m.geom_size[g] = half
    d = mujoco.MjData(m)
    try:
        renderer = mujoco.Renderer(m, height=height, width=width)
    except Exception as exc:  # no GL context: say why
        raise RenderUnavailable(f"MuJoCo offscreen rendering unavailable ({type(exc).__name__}: {exc})") from exc
    idx = np.linspace(0, len(qpos) - 1, frames).round().astype(int)
    images = []
    for i in idx:
        d.qpos[:] = qpos[i]
        j = max(i - 1, 0)
        d.mocap_pos[0] = mpos[min(j, len(mpos) - 1)]
        d.mocap_quat[0] = mquat[min(j, len(mquat) - 1)]
        mujoco.mj_forward(m, d)
        renderer.update_scene(d, camera=camera)
        images.append(renderer.render().copy())
    renderer.close()
    strip = np.concatenate(images, axis=1)
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = Figure(figsize=(strip.shape[1] / 100, strip.shape[0] / 100 + 0.4), dpi=100)
    FigureCanvasAgg(fig)
    ax = fig.add_axes([0, 0, 1, strip.shape[0] / (strip.shape[0] + 40)])
    ax.imshow(strip)
    ax.axis("off")
    t = [f"t={i * env.config.ctrl_dt:.2f}s" for i in idx]
    run = f" ({label})" if label else ""
    fig.suptitle(f"{env.config.task}{run}: " + "  |  ".join(t) + f"   (success at end: {bool(success[-1])})", fontsize=8)
    fig.savefig(path)
    return str(path)
