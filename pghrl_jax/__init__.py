"""pghrl_jax: physics-guided hierarchical rewards for learning to grasp, in JAX and MJX.

Layers (data flows one way): ``mjcf/`` (models) -> ``pghrl_jax.envs`` (MJX physics, contacts,
tasks) -> ``pghrl_jax.rewards`` (terms, gates, variants; uses ``pghrl_jax.grasp_quality``) ->
``pghrl_jax.td3`` (networks, losses, replay, compiled train step) -> ``experiments`` (sweep,
statistics, tables, plots).
"""

__version__ = "0.1.0"

# First, before any backend starts: XLA reads XLA_FLAGS once (see cpu_codegen.py).
from pghrl_jax.cpu_codegen import use_level_2_on_cpu

CPU_OPT_LEVEL = use_level_2_on_cpu()

from pghrl_jax.compile_cache import enable_compile_cache  # noqa: E402
from pghrl_jax.cpu_linalg import use_loop_linalg_on_cpu  # noqa: E402

# Persistent compilation cache (PGHRL_COMPILE_CACHE=off disables it; see compile_cache.py).
COMPILE_CACHE_DIR = enable_compile_cache()
# Cholesky / triangular solves as loops inside CPU programs: jaxlib's LAPACK kernels can
# deadlock XLA's thread pool (PGHRL_CPU_LINALG=lapack keeps them; see cpu_linalg.py).
CPU_LINALG = use_loop_linalg_on_cpu()
