import os

# Tests run on CPU with float32, as CI does; keep XLA from grabbing both cores' worth of threads
# per compile in parallel test workers.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "egl")

# The files that compile the most MJX programs first. This orders a serial run (-n 0) only:
# under xdist, loadfile scheduling reorders files by their test count (--loadscope-reorder, its
# default); with --no-loadscope-reorder it keeps this order, which measured no faster on 2 cores
# (841 against 652-754 s cold, one run each).
HEAVY_FIRST = (
    "test_sweep.py",
    "test_play.py",
    "test_physics_checks.py",
    "test_brax_learner.py",  # where Brax is installed
    "test_env_randomization.py",
    "test_imitation.py",
    "test_env.py",
    "test_td3.py",
    "test_mujoco_engine.py",
    "test_td3_multidevice.py",
)


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


# PGHRL_TEST_COMPILE_LOG=DIR: each worker appends "test<TAB>seconds<TAB>program" for every XLA
# compile (cache hits excluded) to DIR/<worker>.tsv, to find which tests the suite's time goes to.
_COMPILE_LOG = os.environ.get("PGHRL_TEST_COMPILE_LOG")
if _COMPILE_LOG:
    import jax

    _current = {"test": "collect"}

    def _log_compile(event: str, seconds: float, **kwargs) -> None:
        if event == "/jax/core/compile/backend_compile_duration":
            name = kwargs.get("fun_name", "?")
            worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
            with open(os.path.join(_COMPILE_LOG, f"{worker}.tsv"), "a") as f:
                f.write(f"{_current['test']}\t{seconds:.2f}\t{name}\n")

    jax.monitoring.register_event_duration_secs_listener(_log_compile)

    def pytest_runtest_setup(item):  # before the test's fixtures: their compiles count too
        _current["test"] = item.nodeid
