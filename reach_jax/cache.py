"""Where reach_jax keeps what it computes once: reach tables and, on request, compiled XLA programs."""

from __future__ import annotations

import os
import pathlib


def cache_dir() -> pathlib.Path:
    """Where reach tables are cached: ``$REACH_JAX_CACHE`` or ``~/.cache/reach_jax``."""
    root = os.environ.get("REACH_JAX_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "reach_jax")
    return pathlib.Path(root)


def enable_compilation_cache(min_compile_seconds: float = 2.0) -> pathlib.Path:
    """Keep compiled XLA programs on disk (``cache_dir()/xla``) so a new process skips their compile.

    JAX's persistent compilation cache, for programs that took at least ``min_compile_seconds`` to
    compile. The balance rollouts and their gradients take 30–120 s to compile on a CPU; with the cache,
    a second notebook session or CLI call loads them in about a second. Returns the folder used.
    """
    import jax

    path = cache_dir() / "xla"
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_seconds))
    return path
