"""Programs compiled ahead in a background thread and taken when they are needed: the training's
last, shorter epoch (`program.TD3Program.compile_epoch_in_background`) and the evaluations after
training (`evaluate.prepare_evaluate`). XLA's compile releases the GIL, so it overlaps whatever
the caller runs meanwhile.

The thread traces too: it does not see the caller's thread-local JAX contexts (``with
jax.default_matmul_precision(...)``); this code sets precision per layer and through the
environment, never by context.
"""

from __future__ import annotations

import concurrent.futures
import warnings
from collections.abc import Callable

import jax


def tree_signature(tree) -> tuple:
    """A program cache key for arguments shaped like ``tree``: its structure, shapes, dtypes."""
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    return (treedef, tuple((tuple(x.shape), str(x.dtype)) for x in leaves))


def compile_in_background(compile_fn: Callable[[], object], name: str) -> concurrent.futures.Future:
    """``compile_fn()`` (e.g. ``lambda: jitted.lower(shapes).compile()``) in a thread of its own."""
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix=name)
    future = pool.submit(compile_fn)
    pool.shutdown(wait=False)
    return future


def take(pending: concurrent.futures.Future, what: str):
    """The program ``pending`` compiled (waiting for it), or None with a RuntimeWarning if its
    compile failed: the caller then compiles it itself, as without the thread."""
    try:
        return pending.result()
    except Exception as error:  # the run goes on
        warnings.warn(
            f"background compile of {what} failed ({error!r}); compiling it now",
            RuntimeWarning,
            stacklevel=3,
        )
        return None
