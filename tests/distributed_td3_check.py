"""Run by tests/test_distributed.py: the point-mass TD3 run on two processes (jax.distributed,
gloo collectives over localhost, 2 CPU devices each) against one process with 4 devices.

    python tests/distributed_td3_check.py worker PROCESS_ID PORT OUT   (both processes)
    python tests/distributed_td3_check.py single OUT                   (afterwards)

Workers: the full run, a half run into a checkpoint (kept as a copy), its resume to the full
budget (bit for bit against the full run), and the full run with the members split over the two
processes (member_shards=2). Process 0 saves every state as npz in OUT. Single: the same runs on
4 devices of one process, compared with the workers' (float rounding), and the resume of the
two-process checkpoint. Each role prints one JSON line of measurements, then OK.
"""

import os
import sys

ROLE = sys.argv[1]
DEVICES = 2 if ROLE == "worker" else 4  # per process
os.environ["XLA_FLAGS"] = (
    os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={DEVICES}"
)
os.environ.setdefault("JAX_PLATFORMS", "cpu")

import json  # noqa: E402
import shutil  # noqa: E402
import time  # noqa: E402
from types import SimpleNamespace  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

from pghrl_jax import distributed  # noqa: E402
from pghrl_jax.envs.point_mass import PointMassReach  # noqa: E402
from pghrl_jax.td3 import td3_preset, train  # noqa: E402

ENV = PointMassReach()
# 2 epochs of 32 steps x 8 envs; updates start inside the first (learning_starts 64).
CFG = td3_preset(
    "smoke",
    log_every_env_steps=256,
    learning_starts=64,
    save_replay=True,
    normalize_observations=True,
)
FULL, HALF = 512, 256
RUN = dict(num_envs=8, seed=0, num_seeds=2, eval_every_env_steps=256, eval_episodes=2)
TOLERANCE = 1e-4  # relative, per leaf: summation order of the cross-process all-reduce


def leaves(tree) -> list[np.ndarray]:
    return [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]


def values_of(result) -> list[np.ndarray]:
    """The whole state and the final evaluation, gathered from every process."""
    return leaves(distributed.host_values(result.state)) + leaves(result.final_eval)


def save_state(out: str, name: str, result) -> None:
    values = values_of(result)
    if distributed.is_main_process():  # process 0 writes
        np.savez(os.path.join(out, f"{name}.npz"), *values)


def load_state(out: str, name: str) -> list[np.ndarray]:
    with np.load(os.path.join(out, f"{name}.npz")) as f:
        return [f[f"arr_{i}"] for i in range(len(f.files))]


def max_rel_diff(a: list[np.ndarray], b: list[np.ndarray]) -> float:
    assert len(a) == len(b), (len(a), len(b))
    worst = 0.0
    for x, y in zip(a, b):
        assert x.shape == y.shape and x.dtype == y.dtype, (x.shape, y.shape, x.dtype, y.dtype)
        if x.size == 0 or x.dtype.kind not in "fiu":
            continue
        x, y = x.astype(np.float64), y.astype(np.float64)
        worst = max(worst, float(np.max(np.abs(x - y)) / (np.max(np.abs(y)) + 1e-8)))
    return worst


def metric_rows(path: str) -> list[dict]:
    with open(path) as f:
        return [json.loads(line) for line in f if line.strip()]


def worker(process_id: int, port: int, out: str) -> dict:
    args = SimpleNamespace(coordinator=f"localhost:{port}", num_processes=2, process_id=process_id)
    assert distributed.initialize_from(args) == 2
    assert jax.device_count() == 4 and jax.local_device_count() == 2, jax.devices()
    info = {"process": process_id}
    t0 = time.perf_counter()
    full = train(
        ENV, CFG, total_env_steps=FULL, metrics_path=os.path.join(out, "full_metrics.jsonl"), **RUN
    )
    info["full_seconds"] = time.perf_counter() - t0
    save_state(out, "two_full", full)
    ckpt = os.path.join(out, "ckpt_two")
    train(ENV, CFG, total_env_steps=HALF, checkpoint_dir=ckpt, **RUN)
    if distributed.is_main_process():
        shutil.copytree(ckpt, os.path.join(out, "ckpt_two_half"))
    distributed.barrier("copied")
    resumed = train(ENV, CFG, total_env_steps=FULL, checkpoint_dir=ckpt, resume=True, **RUN)
    pairs = zip(
        leaves(distributed.host_values(full.state)), leaves(distributed.host_values(resumed.state))
    )
    same = [np.array_equal(a, b) for a, b in pairs]
    info["resume_bit_for_bit"] = all(same)
    assert all(same), f"{same.count(False)} leaves differ after the two-process resume"
    # A cap that never stops the run: its per-epoch decision is process 0's, broadcast.
    sharded = train(ENV, CFG, total_env_steps=FULL, member_shards=2, max_wall_seconds=1e6, **RUN)
    # Member shard i lives on process i: each process holds one seed's agent, not the other's.
    actor = jax.tree_util.tree_leaves(sharded.state.agent.actor_params)[0]
    assert not actor.is_fully_addressable and actor.addressable_shards[0].data.shape[0] == 1
    save_state(out, "two_members", sharded)
    return info


def single(out: str) -> dict:
    assert jax.device_count() == 4 and jax.process_count() == 1
    info = {}
    full = train(
        ENV,
        CFG,
        total_env_steps=FULL,
        metrics_path=os.path.join(out, "single_metrics.jsonl"),
        **RUN,
    )
    mine = values_of(full)
    info["two_processes_vs_one_max_rel_diff"] = max_rel_diff(load_state(out, "two_full"), mine)
    assert info["two_processes_vs_one_max_rel_diff"] < TOLERANCE, info
    # Only process 0 wrote the metrics: one row per seed and epoch, as one process writes.
    rows = [
        [(r["env_steps"], r["seed"]) for r in metric_rows(os.path.join(out, name))]
        for name in ("full_metrics.jsonl", "single_metrics.jsonl")
    ]
    assert rows[0] == rows[1], rows
    info["metrics_rows"] = len(rows[0])
    # The two-process checkpoint (4 devices over 2 processes) resumes on 1 process of 4 devices,
    # and is refused on 2 devices (another buffer layout), before anything is restored.
    half = os.path.join(out, "ckpt_two_half")
    try:
        train(
            ENV,
            CFG,
            total_env_steps=FULL,
            checkpoint_dir=half,
            resume=True,
            devices=jax.devices()[:2],
            **RUN,
        )
        raise AssertionError("a 4-device checkpoint resumed on 2 devices")
    except ValueError as exc:
        assert "num_devices" in str(exc), exc
    resumed = train(ENV, CFG, total_env_steps=FULL, checkpoint_dir=half, resume=True, **RUN)
    info["resumed_from_two_processes_max_rel_diff"] = max_rel_diff(values_of(resumed), mine)
    assert info["resumed_from_two_processes_max_rel_diff"] < TOLERANCE, info
    assert resumed.training_calls == 2 and resumed.prior_wall_seconds > 0
    # Members split over 2 groups of 2 devices: as on two processes, and as each group alone.
    sharded = train(ENV, CFG, total_env_steps=FULL, member_shards=2, **RUN)
    info["member_shards_two_processes_vs_one_max_rel_diff"] = max_rel_diff(
        load_state(out, "two_members"), values_of(sharded)
    )
    assert info["member_shards_two_processes_vs_one_max_rel_diff"] < TOLERANCE, info
    pair = train(ENV, CFG, total_env_steps=FULL, devices=jax.devices()[:2], **RUN)
    info["member_shards_vs_unsplit_max_rel_diff"] = max_rel_diff(
        values_of(sharded), values_of(pair)
    )
    assert info["member_shards_vs_unsplit_max_rel_diff"] < TOLERANCE, info
    return info


def main() -> int:
    if ROLE == "worker":
        info = worker(int(sys.argv[2]), int(sys.argv[3]), sys.argv[4])
    elif ROLE == "single":
        info = single(sys.argv[2])
    else:
        raise SystemExit(f"unknown role {ROLE!r}: worker or single")
    print(json.dumps(info))
    print("OK", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
