"""Run by tests/test_td3_multidevice.py in a subprocess with 4 virtual CPU devices (the XLA flag
must be set before jax is imported). Prints one JSON line of measurements, then OK."""

import os

os.environ["XLA_FLAGS"] = (
    os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=4"
)
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.sharding import PartitionSpec as P  # noqa: E402

from pghrl_jax.envs.point_mass import PointMassReach  # noqa: E402
from pghrl_jax.envs.wrappers import BatchedAutoReset  # noqa: E402
from pghrl_jax.td3 import td3_preset, train  # noqa: E402
from pghrl_jax.td3.normalizer import normalizer_init, normalizer_update  # noqa: E402
from pghrl_jax.td3.program import AXIS, get_program  # noqa: E402
from pghrl_jax.td3.replay import Transition  # noqa: E402


def max_rel_diff(a, b) -> float:
    worst = 0.0
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        x, y = np.asarray(x, np.float64), np.asarray(y, np.float64)
        worst = max(worst, float(np.max(np.abs(x - y)) / (np.max(np.abs(y)) + 1e-8)))
    return worst


def replicas_identical(tree) -> bool:
    for x in jax.tree_util.tree_leaves(tree):
        shards = [np.asarray(s.data) for s in x.addressable_shards]
        if not all(np.array_equal(shards[0], s) for s in shards[1:]):
            return False
    return True


def main() -> None:
    devices = jax.devices()
    assert len(devices) == 4, devices
    out = {}
    env = PointMassReach()

    # 1. One gradient update with the batch split over 4 devices == the same batch on 1 device
    #    (no target noise, so both see identical numbers; gradients are means over the batch).
    cfg = td3_preset("smoke", target_noise=0.0, normalize_observations=True, batch_size=64)
    p1 = get_program(env, cfg, 8, tuple(devices[:1]))
    p4 = get_program(env, cfg, 8, tuple(devices))
    agent = jax.tree_util.tree_map(lambda x: x[0], p1.init([0]).agent)
    keys = jax.random.split(jax.random.PRNGKey(1), 5)
    agent = agent.replace(
        normalizer=normalizer_update(agent.normalizer, 2.0 + jax.random.normal(keys[0], (100, 6)))
    )
    batch = Transition(
        obs=jax.random.normal(keys[1], (64, 6)),
        action=jax.random.uniform(keys[2], (64, 2), minval=-1, maxval=1),
        reward=jax.random.normal(keys[3], (64,)),
        next_obs=jax.random.normal(keys[4], (64, 6)),
        discount=jnp.ones((64,)),
    )
    agent, batch = jax.device_get((agent, batch))  # host arrays: each program places them itself
    diffs = []
    for actor_step in (False, True):
        a1, m1 = p1.update_fn()(agent, batch, jax.random.PRNGKey(2), actor_step)
        a4, m4 = p4.update_fn()(agent, batch, jax.random.PRNGKey(2), actor_step)
        diffs.append(max_rel_diff(a4, a1))
        diffs.append(
            abs(float(m4["critic_loss"]) - float(m1["critic_loss"])) / abs(float(m1["critic_loss"]))
        )
        assert replicas_identical(a4)
    out["update_max_rel_diff"] = max(diffs)
    assert out["update_max_rel_diff"] < 1e-5, diffs

    # 2. The normaliser update summed over devices == one update on the whole batch.
    x = 3.0 + 2.0 * jax.random.normal(jax.random.PRNGKey(3), (32, 6))
    mask = (jnp.arange(32) % 3 != 0).astype(jnp.float32)
    sharded = jax.jit(
        jax.shard_map(
            lambda s, b, m: normalizer_update(s, b, m, axis_name=AXIS),
            mesh=p4.mesh,
            in_specs=(P(), P(AXIS), P(AXIS)),
            out_specs=P(),
            check_vma=False,
        )
    )
    x, mask = jax.device_get((x, mask))
    whole = normalizer_update(normalizer_init(6), x, mask)
    split = sharded(normalizer_init(6), x, mask)
    out["normalizer_max_rel_diff"] = max_rel_diff(split, whole)
    assert out["normalizer_max_rel_diff"] < 1e-5

    # 3. Training on 4 devices, 2 vmapped seeds: replicas stay identical, each device fills its
    #    own buffer slice, and resume is bit-for-bit. 1,088 env steps = 4 epochs of 32 steps and
    #    a last one of 8, whose program compiles in a background thread (sharded like the rest).
    cfg = td3_preset(
        "smoke", log_every_env_steps=256, save_replay=True, normalize_observations=True
    )
    t0 = time.perf_counter()
    full = train(env, cfg, num_envs=8, total_env_steps=1088, seed=0, num_seeds=2)
    out["train_seconds"] = time.perf_counter() - t0
    assert replicas_identical(full.state.agent) and replicas_identical(full.state.counters)
    sizes = np.asarray(full.state.replay.size)
    assert sizes.shape == (2, 4) and np.all(sizes == 1088 // 4), sizes
    assert all(
        np.all(np.isfinite(np.asarray(v))) for v in jax.tree_util.tree_leaves(full.policy_params)
    )
    with tempfile.TemporaryDirectory() as d:
        train(env, cfg, num_envs=8, total_env_steps=512, seed=0, num_seeds=2, checkpoint_dir=d)
        resumed = train(
            env,
            cfg,
            num_envs=8,
            total_env_steps=1088,
            seed=0,
            num_seeds=2,
            checkpoint_dir=d,
            resume=True,
        )
    same = all(
        np.array_equal(np.asarray(a), np.asarray(b))
        for a, b in zip(
            jax.tree_util.tree_leaves(full.state), jax.tree_util.tree_leaves(resumed.state)
        )
    )
    out["resume_bit_for_bit"] = same
    assert same
    assert full.history[-1]["critic_updates"] > 0

    # 4. The sharded training step steps every seed's local envs as one flat batch and writes each
    #    device's envs into its own buffer slice. Replaying the buffer's actions through the plain,
    #    unsharded env from the same initial state must give the buffer's observations and rewards:
    #    a mix-up of envs, seeds or devices in that reshape would not.
    out["replayed_env_steps"] = replay_env_steps_match(
        env, cfg, full.state.replay, num_envs=8, num_devices=len(devices)
    )
    assert out["replayed_env_steps"] == 2 * 1088, out  # the whole run, both seeds

    print(json.dumps(out))
    print("OK")


def replay_env_steps_match(env, cfg, replay, num_envs: int, num_devices: int) -> int:
    """Steps the buffer's actions through the unsharded env, asserting it reproduces the buffer;
    returns how many env steps (all seeds) were replayed."""
    local_envs = num_envs // num_devices
    sizes = np.asarray(replay.size)  # (seeds, devices), transitions per device slice
    num_seeds = sizes.shape[0]
    program = get_program(env, cfg, num_envs, tuple(jax.devices()[:1]))
    env_state = jax.device_get(program.init(list(range(num_seeds))).collect.env_state)
    data = jax.device_get(replay.data)
    local_capacity = data.obs.shape[1] // num_devices
    steps = int(sizes[0, 0]) // local_envs

    def buffer_rows(leaf, step):
        """(seeds, num_envs, ...) rows of ``step``: env d * local_envs + i is row step * local_envs + i
        of device d's slice."""
        rows = [
            d * local_capacity + step * local_envs + i
            for d in range(num_devices)
            for i in range(local_envs)
        ]
        return np.asarray(leaf)[:, rows]

    step_fn = jax.jit(jax.vmap(BatchedAutoReset(env, num_envs).step))
    for step in range(steps):
        obs, action, reward, next_obs = (
            buffer_rows(x, step) for x in (data.obs, data.action, data.reward, data.next_obs)
        )
        np.testing.assert_allclose(
            obs, np.asarray(env_state.obs), rtol=1e-5, atol=1e-5, err_msg=f"obs, step {step}"
        )
        env_state = step_fn(env_state, jnp.asarray(action))
        np.testing.assert_allclose(
            next_obs,
            np.asarray(env_state.info["final_obs"]),
            rtol=1e-5,
            atol=1e-5,
            err_msg=f"next_obs, step {step}",
        )
        np.testing.assert_allclose(
            reward,
            np.asarray(env_state.reward),
            rtol=1e-5,
            atol=1e-5,
            err_msg=f"reward, step {step}",
        )
    return steps * num_envs * num_seeds


if __name__ == "__main__":
    sys.exit(main())
