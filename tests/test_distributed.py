"""jax.distributed: the settings a process starts from, and the TD3 program over two processes on
localhost (gloo collectives between CPU processes) against one process of 4 devices."""

import os
import socket
import subprocess
import sys
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from pghrl_jax import distributed
from pghrl_jax.distributed import DistributedSettings, settings_from

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(REPO, "tests", "distributed_td3_check.py")
TIMEOUT = 900  # seconds per role; about 260 s for the workers and 160 s alone on a busy 2-core CPU


def cli(coordinator=None, num_processes=None, process_id=None):
    return SimpleNamespace(
        coordinator=coordinator, num_processes=num_processes, process_id=process_id
    )


def test_command_line_settings_need_all_three():
    got = settings_from(cli("10.0.0.1:1234", 4, 3), environ={})
    assert got == DistributedSettings("10.0.0.1:1234", 4, 3, "command line")
    with pytest.raises(ValueError, match="missing --process-id"):
        settings_from(cli("10.0.0.1:1234", 4), environ={})
    with pytest.raises(ValueError, match=r"--process-id must be in \[0, 4\)"):
        settings_from(cli("10.0.0.1:1234", 4, 4), environ={})


def test_one_process_unless_told_otherwise():
    assert settings_from(cli(), environ={}) is None
    assert settings_from(None, environ={"SLURM_STEP_NUM_TASKS": "1"}) is None
    # --num-processes 1 wins over a launcher of several tasks.
    assert settings_from(cli(num_processes=1), environ={"SLURM_STEP_NUM_TASKS": "8"}) is None
    assert distributed.initialize_from(cli(), environ={}) == 1
    assert not jax.distributed.is_initialized()


def test_environment_and_cluster_settings():
    env = {"JAX_COORDINATOR_ADDRESS": "head:5000", "JAX_NUM_PROCESSES": "2", "JAX_PROCESS_ID": "1"}
    want = DistributedSettings("head:5000", 2, 1, "environment")
    assert settings_from(cli(), environ=env) == want
    # The command line wins over the environment.
    assert settings_from(cli("other:1", 3, 0), environ=env).coordinator == "other:1"
    with pytest.raises(ValueError, match="together"):
        settings_from(
            cli(), environ={"JAX_COORDINATOR_ADDRESS": "head:5000", "JAX_PROCESS_ID": "1"}
        )
    # A launcher of several tasks, or --coordinator auto: JAX's cluster detection fills in all.
    slurm = settings_from(cli(), environ={"SLURM_STEP_NUM_TASKS": "8"})
    assert (slurm.coordinator, slurm.num_processes, slurm.process_id) == (None, None, None)
    assert "SLURM" in slurm.source
    assert settings_from(cli("auto"), environ={}).source == "cluster detection"
    with pytest.raises(ValueError, match="OMPI_COMM_WORLD_SIZE must be an integer"):
        settings_from(cli(), environ={"OMPI_COMM_WORLD_SIZE": "two"})


def test_host_values_reads_local_arrays_as_device_get():
    tree = {"a": jnp.arange(6.0).reshape(2, 3), "b": (jnp.int32(4), np.ones(2))}
    got = distributed.host_values(tree)
    want = jax.device_get(tree)
    for x, y in zip(jax.tree_util.tree_leaves(got), jax.tree_util.tree_leaves(want)):
        assert isinstance(x, np.ndarray) and x.dtype == np.asarray(y).dtype
        np.testing.assert_array_equal(x, y)
    assert distributed.is_main_process()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _finish(proc: subprocess.Popen, name: str) -> str:
    try:
        out, _ = proc.communicate(timeout=TIMEOUT)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        raise AssertionError(f"{name} ran past {TIMEOUT} s:\n{out[-4000:]}") from None
    assert proc.returncode == 0 and out.strip().endswith("OK"), f"{name} failed:\n{out[-6000:]}"
    return out


@pytest.mark.slow
@pytest.mark.timeout(2000)  # two processes of up to 900 s each
def test_two_processes_match_one_and_resume(tmp_path):
    env = dict(os.environ, PYTHONPATH=REPO, JAX_PLATFORMS="cpu")
    env.pop("XLA_FLAGS", None)
    port = _free_port()
    workers = [
        subprocess.Popen(
            [sys.executable, SCRIPT, "worker", str(i), str(port), str(tmp_path)],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for i in range(2)
    ]
    try:
        outputs = [_finish(w, f"process {i}") for i, w in enumerate(workers)]
    finally:
        for w in workers:  # one failed: the other would wait for it until the runtime's timeout
            if w.poll() is None:
                w.kill()
    proc = subprocess.Popen(
        [sys.executable, SCRIPT, "single", str(tmp_path)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    outputs.append(_finish(proc, "one process of 4 devices"))
    for out in outputs:
        print(out.strip().splitlines()[-2])
