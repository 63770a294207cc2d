"""Where reach_jax keeps what it computes once: reach tables, compiled XLA programs and, for the CLI, traced ones."""

from __future__ import annotations

import functools
import hashlib
import os
import pathlib
import re


def cache_dir() -> pathlib.Path:
    """Where reach tables are cached: ``$REACH_JAX_CACHE`` or ``~/.cache/reach_jax``."""
    root = os.environ.get("REACH_JAX_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "reach_jax")
    return pathlib.Path(root)


def enable_compilation_cache(min_compile_seconds: float = 0.0) -> pathlib.Path:
    """Keep compiled XLA programs on disk (``cache_dir()/xla``) so a new process skips their compile.

    JAX's persistent compilation cache, for programs that took at least ``min_compile_seconds`` to
    compile. The balance rollouts and their gradients take 30–120 s to compile on a CPU; with the cache,
    a second notebook session or CLI call loads them in about a second. The default 0 also keeps the
    small programs of eager operations (controller design, metrics): on a 2-core CPU their ~150
    compiles took 7 s of each ``reach-jax balance`` call under JAX's default threshold (1 s), 1.5 s
    from the cache. Returns the folder used. ``REACH_JAX_NO_COMPILATION_CACHE=1`` makes this a no-op.
    """
    import jax

    path = cache_dir() / "xla"
    if os.environ.get("REACH_JAX_NO_COMPILATION_CACHE"):  # set by the test suite: see tests/conftest.py
        return path
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_seconds))
    return path


@functools.cache
def source_digest() -> str:
    """sha256 of reach_jax's own ``.py`` files: a traced program is stale once the code that traced it changed."""
    root = pathlib.Path(__file__).parents[1]  # the package: this file lives in reach_jax/_util/
    h = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def exported_call(name: str, fn, args: tuple, key: str):
    """``fn(*args)`` through a ``jax.export`` program kept on disk (``cache_dir()/exported``).

    The persistent compilation cache skips XLA's compile but not the tracing and lowering before it,
    which for an MJX rollout take 10–15 s on a 2-core CPU; a serialized export skips those too (about
    0.3 s to load and lower). ``fn`` must be pure and jittable, its result a pytree of dicts, lists and
    tuples. ``key`` must name everything the program depends on besides the shapes, dtypes and tree
    structure of ``args``: closed-over values and the static (non-array) parts of the arguments' pytrees.
    The file name also hashes reach_jax's source, the JAX version, the backend and the x64 flag.
    Without ``flatbuffers`` (jax.export's serializer) or when the export fails it runs ``jax.jit(fn)``.
    """
    import jax
    import jax.numpy as jnp
    import jaxlib

    leaves, in_tree = jax.tree.flatten(args)
    leaves = [jnp.asarray(x) for x in leaves]
    avals = [(x.shape, str(x.dtype), bool(getattr(x, "weak_type", False))) for x in leaves]
    tree = re.sub(r" at 0x[0-9a-fA-F]+", "", str(in_tree))  # object addresses differ in every process
    ident = repr((name, key, tree, avals, jax.__version__, jaxlib.__version__, jax.default_backend(),
                  bool(jax.config.jax_enable_x64), source_digest()))  # fmt: skip
    path = cache_dir() / "exported" / f"{name}-{hashlib.sha256(ident.encode()).hexdigest()[:32]}.jaxexport"
    exp = _load_export(path)
    if exp is None:

        def flat(*xs):
            return fn(*jax.tree.unflatten(in_tree, xs))

        try:
            exp = jax.export.export(jax.jit(flat))(*[jax.ShapeDtypeStruct(x.shape, x.dtype) for x in leaves])
            blob = exp.serialize()
        except Exception:  # noqa: BLE001 -- only a cache: no serializer, or a program export refuses
            return jax.jit(fn)(*args)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
            tmp.write_bytes(blob)
            os.replace(tmp, path)  # atomic: a concurrent reader sees the old file or the whole new one
        except OSError:
            pass  # a read-only cache folder: still correct, only not faster next time
    return jax.jit(exp.call)(*leaves)


def _load_export(path: pathlib.Path):
    import jax

    try:
        return jax.export.deserialize(bytearray(path.read_bytes()))
    except FileNotFoundError:
        return None
    except Exception:  # noqa: BLE001 -- a truncated or foreign file: export again and overwrite it
        return None
