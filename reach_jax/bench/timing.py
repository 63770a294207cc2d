"""How every ``reach-jax bench`` figure is taken, and the record it is kept in.

Compile time is measured apart from run time: ``fn.lower(*args).compile()``
for a jitted function (:func:`time_compiled`), or the first call less the
median run for an eager entry point that compiles inside (:func:`time_eager`).
Every clock is read after ``jax.block_until_ready``. A figure is the median
of ``repeat`` timed calls after one warm-up call, with the spread (min–max).
"""

from __future__ import annotations

import dataclasses
import platform
import statistics
import time

import jax


@dataclasses.dataclass
class Row:
    """One benchmark figure.

    Attributes:
        name: what was timed.
        batch: lanes (targets, scenarios, table cells) per call.
        compile_s: compile time (s); None where nothing is compiled (a SciPy loop).
        median_s, min_s, max_s: run time of one call (s) over the repeats.
        per_s: ``work / median_s``: targets/s, steps/s, cells/s.
        unit: the unit of ``per_s``.
        work: units of work per call (``batch`` unless said otherwise, e.g. batch × steps).
        note: valid fraction, accuracy, what differs from the other rows.
        group: the benchmark it belongs to (posture, full, table, rollout, tune, energy).
        peer: True for a peer (not reach_jax), for the ratios and the plot.
    """

    name: str
    batch: int
    compile_s: float | None
    median_s: float
    min_s: float
    max_s: float
    per_s: float
    unit: str = "targets/s"
    work: float | None = None
    note: str = ""
    group: str = ""
    peer: bool = False


def row_from_times(name: str, batch: int, compile_s, times, work=None, **kw) -> Row:
    """A :class:`Row` from run times (s) of ``repeat`` calls; ``work`` defaults to ``batch``."""
    med = statistics.median(times)
    work = batch if work is None else work
    return Row(name, batch, compile_s, med, min(times), max(times), work / med, work=work, **kw)


def time_compiled(fn, args, repeat: int, **static):
    """(compile seconds, run seconds per repeat, output) of a jitted ``fn`` on ``args``.

    ``fn.lower(*args, **static).compile()`` is timed as the compile; one warm-up
    call; then ``repeat`` calls, each ended by ``block_until_ready``.
    """
    t0 = time.perf_counter()
    compiled = fn.lower(*args, **static).compile()
    compile_s = time.perf_counter() - t0
    out = compiled(*args)
    jax.block_until_ready(out)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = compiled(*args)
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
    return compile_s, times, out


def time_eager(fn, repeat: int):
    """(run seconds per repeat after one warm-up call, output, warm-up seconds) of an eager ``fn()``.

    The warm-up includes any compilation, so its time is the "first call" figure;
    ``first - median(times)`` estimates the compile.
    """
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    times = []
    for _ in range(max(repeat, 1)):
        t0 = time.perf_counter()
        out = fn()
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
    return times, out, first


def time_host(fn, repeat: int = 1):
    """(run seconds per repeat, output) of a host (NumPy/SciPy/C) ``fn()``; no warm-up needed."""
    times, out = [], None
    for _ in range(max(repeat, 1)):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return times, out


def environment() -> dict:
    """Device, versions and host: what a figure needs next to it to be reproduced."""
    dev = jax.devices()[0]
    try:
        import mujoco

        mj = mujoco.__version__
    except ImportError:
        mj = None
    try:
        from importlib.metadata import version

        from reach_jax._util.mjx import mjx

        mjx()

        mjx_v = version("mujoco-mjx")
    except Exception:  # noqa: BLE001 - optional
        mjx_v = None
    import numpy as np

    return {
        "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}",
        "device_count": jax.local_device_count(),
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": _cpu_count(),
        "jax": jax.__version__,
        "jaxlib": _dist_version("jaxlib"),
        "mujoco": mj,
        "mujoco_mjx": mjx_v,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "date": time.strftime("%Y-%m-%d %H:%M %Z"),
        "x64": bool(jax.config.jax_enable_x64),
    }


def check_save(parser, path: str | None) -> None:
    """A script's ``--save`` path: ``parser.error`` now, before any work, when its folder is not writable (no empty
    file is left behind)."""
    import os

    if path:
        folder = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(folder) or not os.access(folder, os.W_OK):
            parser.error(f"--save {path}: {folder} is not a writable folder")


def save_json(path: str | None, result: dict) -> None:
    """Write a script's ``result`` as JSON to ``path`` (nothing when None), with :func:`environment` as "env"."""
    if path:
        import json

        with open(path, "w") as f:
            json.dump({"env": environment(), **result}, f, indent=1)


def _cpu_count() -> int:
    import os

    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _dist_version(name: str) -> str | None:
    """An installed distribution's version, without importing it (None if not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return None


def fmt_row(row: Row) -> str:
    """One aligned text line for a figure."""
    comp = f"compile {row.compile_s:6.2f} s" if row.compile_s is not None else "compile      -  "
    return (
        f"  {row.name:<34} batch {row.batch:>10,}  {comp}  run {row.median_s * 1e3:10.3f} ms "
        f"[{row.min_s * 1e3:.3f}–{row.max_s * 1e3:.3f}]  {row.per_s:12.4g} {row.unit}  {row.note}"
    )
