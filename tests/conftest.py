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
    "test_joint.py",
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
