import os

# Tests run on CPU with float32, as CI does; keep XLA from grabbing both cores' worth of threads
# per compile in parallel test workers.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "egl")
