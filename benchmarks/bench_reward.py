"""Cost of grasp quality, Ferrari-Canny epsilon and the full reward, jit(vmap) per batch size.

Inputs are random cube grasps (``--slots`` padded contact slots, a random number of them active),
built on the device. Each cell is the median wall time of one call after a compile call; fast
calls are looped so one timed sample lasts at least 5 ms. With ``--env-step-json`` (the file
``benchmarks/bench_env.py`` writes, or ``{"<batch>": seconds_per_env_step, ...}``) the reward's
cost is also given as a fraction of one batched env step of the same batch.

    python benchmarks/bench_reward.py                       # CPU: batches 1,64,1024,4096
    python benchmarks/bench_reward.py --batches 1,1024,16384 --env-step-json \\
        benchmarks/results/env_gpu.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import jaxlib
import numpy as np

try:
    from benchmarks.common import environment_record, print_table, write_json
except ImportError:  # run as a script from a checkout that is not installed
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks.common import environment_record, print_table, write_json

from pghrl_jax.envs.config import EnvConfig
from pghrl_jax.grasp_quality import ferrari_canny_epsilon, grasp_quality
from pghrl_jax.rewards import make_reward_fn
from pghrl_jax.types import ContactSummary, RewardInputs

HALF = EnvConfig().cube_side / 2  # [m] half the training cube's side


def random_inputs(key, slots: int) -> RewardInputs:
    """One env's inputs: contacts on random cube faces, 0..slots of them active."""
    k = jax.random.split(key, 8)
    face = jax.random.randint(k[0], (slots,), 0, 6)
    axis, sign = face // 2, jnp.where(face % 2 == 1, 1.0, -1.0)
    on_face = jax.nn.one_hot(axis, 3)
    pos = jax.random.uniform(k[1], (slots, 3), minval=-HALF, maxval=HALF)
    pos = pos * (1 - on_face) + on_face * (sign * HALF)[:, None]
    normal = -on_face * sign[:, None]
    t1 = jnp.cross(normal, jax.random.normal(k[2], (slots, 3)))
    t1 = t1 / jnp.linalg.norm(t1, axis=-1, keepdims=True)
    frame = jnp.stack([normal, t1, jnp.cross(normal, t1)], axis=1)
    n_active = jax.random.randint(k[3], (), 0, slots + 1)
    active = jax.random.permutation(k[4], jnp.arange(slots)) < n_active
    center = jnp.array([0.4, 0.0, HALF])
    f32 = lambda x: jnp.asarray(x, jnp.float32)
    quality = grasp_quality(pos + center, frame, active, center, f32(HALF))
    return RewardInputs(
        dist_obj_hand=jax.random.uniform(k[5], (), minval=0.0, maxval=0.3),
        finger_angles=jax.random.uniform(k[6], (3,), minval=0.0, maxval=1.3),
        finger_open=f32(0.2),
        finger_closed=f32(1.2),
        finger_action=jax.random.uniform(k[7], (3,), minval=-1, maxval=1),
        contacts=ContactSummary(
            pos=pos + center,
            frame=frame,
            force=jnp.zeros((slots, 3)),
            active=active,
            finger_finger=n_active > slots - 1,
            object_table=n_active < 3,
            hand_table=jnp.asarray(False),
        ),
        object_center=center,
        object_half_side=f32(HALF),
        task_error=jax.random.uniform(k[5], (), minval=0.0, maxval=0.06),
        task_error_scale=f32(0.05),
        lifted=n_active >= 3,
        quality=quality,
        prev_potential=f32(0.0),
    )


def make_benchmarks(variant: str, friction: float):
    reward_fn = make_reward_fn(variant)

    def quality(x: RewardInputs):
        c = x.contacts
        q = grasp_quality(c.pos, c.frame, c.active, x.object_center, x.object_half_side)
        return q.q_vew, q.rank

    def full_reward(x: RewardInputs):
        """What the env pays per step: grasp quality (once) and the variant's reward."""
        c = x.contacts
        q = grasp_quality(c.pos, c.frame, c.active, x.object_center, x.object_half_side)
        return reward_fn(x.replace(quality=q))

    def ferrari(x: RewardInputs):
        c = x.contacts
        return ferrari_canny_epsilon(
            c.pos, c.frame, c.active, x.object_center, x.object_half_side, friction
        )

    return {
        "grasp_quality": jax.jit(jax.vmap(quality)),
        "ferrari_canny": jax.jit(jax.vmap(ferrari)),
        f"reward_{variant}": jax.jit(jax.vmap(full_reward)),
        # The reward alone, as the env calls it: the grasp quality comes with its inputs (the env
        # computes it once per step for its own metrics too).
        f"reward_{variant}_given_quality": jax.jit(jax.vmap(reward_fn)),
    }


def time_call(fn, args, repeats: int, budget_s: float) -> tuple[float, float]:
    """(compile + first call seconds, median seconds per call)."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn(args))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(fn(args))
    single = time.perf_counter() - t0
    inner = max(1, int(0.005 / max(single, 1e-9)))
    n = int(np.clip(budget_s / max(single * inner, 1e-9), 3, repeats))
    samples = []
    for _ in range(n):
        t0 = time.perf_counter()
        for _ in range(inner):
            out = fn(args)
        jax.block_until_ready(out)
        samples.append((time.perf_counter() - t0) / inner)
    return first, float(np.median(samples))


def load_env_step_times(path: str | None) -> dict[int, float]:
    """Seconds per batched env (control) step, by batch size, from bench_env's JSON or a map."""
    if not path:
        return {}
    data = json.loads(Path(path).read_text())
    if isinstance(data, dict) and "rows" in data:
        return {
            int(r["batch"]): r["batch"] / r["env_ctrl_sps"]
            for r in data["rows"]
            if r.get("env_ctrl_sps")
        }
    if isinstance(data, dict):
        return {int(b): float(t) for b, t in data.items()}
    raise ValueError(f"{path}: expected bench_env.py's JSON or {{batch: seconds}}")


def main(argv=None):
    on_accelerator = jax.devices()[0].platform != "cpu"
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument(
        "--batches",
        default="1,64,1024,4096,16384" if on_accelerator else "1,64,1024,4096",
        help="comma-separated batch sizes",
    )
    p.add_argument("--repeats", type=int, default=20, help="at most this many timed samples")
    p.add_argument("--budget", type=float, default=2.0, help="seconds of timing per cell, about")
    p.add_argument("--slots", type=int, default=16, help="padded contact slots per env")
    p.add_argument("--variant", default="pghrl")
    p.add_argument("--friction", type=float, default=1.0)
    p.add_argument(
        "--fc-max-batch",
        type=int,
        default=None,
        help="largest batch for ferrari_canny (default: all on GPU, 1024 on CPU: it is slow)",
    )
    p.add_argument("--env-step-json", default=None)
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)

    batches = [int(b) for b in args.batches.split(",")]
    fc_max = args.fc_max_batch or (max(batches) if on_accelerator else 1024)
    env_step = load_env_step_times(args.env_step_json)
    record = environment_record()
    fns = make_benchmarks(args.variant, args.friction)
    make_batch = jax.jit(
        lambda key, n: jax.vmap(lambda k: random_inputs(k, args.slots))(jax.random.split(key, n)),
        static_argnums=1,
    )
    rows = []
    for batch in batches:
        inputs = jax.block_until_ready(make_batch(jax.random.PRNGKey(batch), batch))
        for name, fn in fns.items():
            if name == "ferrari_canny" and batch > fc_max:
                continue
            first, median = time_call(fn, inputs, args.repeats, args.budget)
            row = {
                "fn": name,
                "batch": batch,
                "median_ms": median * 1e3,
                "per_env_us": median / batch * 1e6,
                "first_call_s": first,
                "env_step_ms": None,
                "frac_of_env_step": None,
            }
            if batch in env_step:
                row["env_step_ms"] = env_step[batch] * 1e3
                row["frac_of_env_step"] = median / env_step[batch]
            rows.append(row)
            print(
                f"{name:>16s}  batch {batch:>6d}  {median * 1e3:10.3f} ms  "
                f"{median / batch * 1e6:9.3f} us/env  (first call {first:.2f} s)",
                flush=True,
            )
    print(
        f"\nreward cost on {record['device']} ({record['platform']}), {args.slots} contact "
        f"slots, jax {record['versions']['jax']}"
    )
    columns = ["fn", "batch", "median_ms", "per_env_us", "first_call_s"]
    if env_step:
        columns += ["env_step_ms", "frac_of_env_step"]
    print_table(rows, columns)
    out = args.out or f"benchmarks/results/reward_{record['platform']}.json"
    write_json(
        out,
        {
            "benchmark": "reward_cost",
            "env": record,
            "devices": [str(d) for d in jax.devices()],
            "jax_version": jax.__version__,
            "jaxlib_version": jaxlib.__version__,
            "batches": batches,
            "slots": args.slots,
            "variant": args.variant,
            "friction": args.friction,
            "ferrari_canny_max_batch": fc_max,
            "env_step_json": args.env_step_json,
            "rows": rows,
        },
    )
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
