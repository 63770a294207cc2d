"""``reach-jax bench floor``: what one solve must cost at least, and how far a measured time is from it.

* :func:`reach_jax.bench.opcount.count_ops` counts a program's floating-point operations,
  transcendental calls and compulsory bytes (its conventions are in that module);
  :func:`reach_jax.bench.opcount.xla_cost` asks XLA's own cost analysis, for a cross-check.
* :func:`device_ceilings` measures the device's compute ceiling (a large
  square matmul) and bandwidth ceiling (a large elementwise copy), once per
  process.
* :func:`floor` holds a measured time against ``max(compute floor,
  bandwidth floor)``; :func:`fmt_floor` prints it on one line.
"""

from __future__ import annotations

import math
import statistics
import time

import jax
import jax.numpy as jnp

from reach_jax.bench.opcount import OpCount

# ----------------------------------------------------------------------------- device ceilings

_CEILINGS: dict = {}


def _sizes(platform: str, quick: bool) -> tuple[int, int]:
    """(matmul n, copy bytes) for a platform."""
    if platform == "cpu":
        return (512, 8 << 20) if quick else (2048, 64 << 20)
    return (2048, 32 << 20) if quick else (8192, 256 << 20)


def device_ceilings(dtype="float32", device=None, quick: bool = False, repeat: int = 5) -> dict:
    """Measure the device's compute and bandwidth ceilings, once per (device, dtype, quick) per process.

    Compute: ``a @ b`` of two n × n matrices at ``Precision.HIGHEST``
    (2·n³ flops; n = 2048 on CPU, 8192 on an accelerator, 512 / 2048 with
    ``quick``). HIGHEST keeps float32 matmuls on GPUs off TF32 tensor cores,
    so the ceiling is the float32 arithmetic rate that elementwise float32
    code could at best reach.

    Bandwidth: ``x + 1`` of a 64 MiB (CPU) or 256 MiB (accelerator) array,
    8 / 32 MiB with ``quick`` (bytes = read + write = 2·nbytes; a quick CPU
    copy may partly sit in the last-level cache and read high). The input is
    donated, so the result overwrites it in place and each call feeds the
    next: that is the memory system's rate. ``copy_fresh_bytes_per_s`` is the
    same op writing a newly allocated result each call, as a program's
    outputs are; on CPU the first touch of fresh pages makes it several times
    slower (2.3 against 16 GB/s on a 2-core VM).

    Each program is jitted and compiled apart, called once to warm up, then
    timed ``repeat`` times, each call ended by ``block_until_ready``; the
    median counts.

    Args:
        dtype: "float32" or "float64" (float64 needs ``jax_enable_x64``).
        device: a ``jax.Device``; default ``jax.devices()[0]``.

    Returns:
        ``{"matmul_flops_per_s", "copy_bytes_per_s", "copy_fresh_bytes_per_s",
        "matmul_n", "copy_bytes", "matmul_s", "copy_s", "device", "dtype",
        "quick"}`` (flop/s, byte/s, s; ``copy_bytes`` is read + write of one call).
    """
    from reach_jax.bench.timing import time_compiled

    device = device if device is not None else jax.devices()[0]
    dt = jnp.dtype(dtype)
    if jax.dtypes.canonicalize_dtype(dt) != dt:
        raise ValueError(f"device_ceilings: {dt.name} needs jax_enable_x64")
    key = (device.platform, device.id, getattr(device, "device_kind", ""), dt.name, bool(quick), repeat)
    if key in _CEILINGS:
        return dict(_CEILINGS[key])
    n, nbytes = _sizes(device.platform, quick)
    k1, k2 = jax.random.split(jax.random.key(0))
    a = jax.device_put(jax.random.uniform(k1, (n, n), dt), device)
    b = jax.device_put(jax.random.uniform(k2, (n, n), dt), device)
    matmul = jax.jit(lambda a, b: jnp.matmul(a, b, precision=jax.lax.Precision.HIGHEST))
    _, mm_times, _ = time_compiled(matmul, (a, b), repeat)
    del a, b

    x = jax.device_put(jnp.zeros((nbytes // dt.itemsize,), dt), device)
    inplace = jax.jit(lambda x: x + 1, donate_argnums=0).lower(x).compile()
    x = inplace(x)  # warm-up
    jax.block_until_ready(x)
    cp_times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        x = inplace(x)
        jax.block_until_ready(x)
        cp_times.append(time.perf_counter() - t0)
    _, fresh_times, _ = time_compiled(jax.jit(lambda x: x + 1), (x,), repeat)

    mm_s, cp_s = statistics.median(mm_times), statistics.median(cp_times)
    copy_bytes = 2 * x.size * dt.itemsize
    out = {
        "matmul_flops_per_s": 2.0 * n**3 / mm_s,
        "copy_bytes_per_s": copy_bytes / cp_s,
        "copy_fresh_bytes_per_s": copy_bytes / statistics.median(fresh_times),
        "matmul_n": n,
        "copy_bytes": copy_bytes,
        "matmul_s": mm_s,
        "copy_s": cp_s,
        "device": f"{device.platform}:{getattr(device, 'device_kind', '')}",
        "dtype": dt.name,
        "quick": bool(quick),
    }
    _CEILINGS[key] = out
    return dict(out)


# ----------------------------------------------------------------------------- the floor


def floor(count: OpCount, ceilings: dict, measured_s: float, lanes: int, include_other: bool = False) -> dict:
    """Hold a measured time against the floors of the device.

    ``compute_floor_s = (flops + transcendentals) / matmul_flops_per_s``: the
    time if every operation ran at the matmul's rate. It is a lower bound
    that elementwise code does not reach, least on CPUs, where the matmul
    keeps the FMA vector units full (two flops per lane per cycle) and a
    transcendental costs tens of cycles, not one. ``include_other`` adds the
    comparisons and selects to the operations. ``bandwidth_floor_s =
    bytes_io / copy_bytes_per_s``. ``floor_s`` is the larger; ``bound`` says
    which.

    Args:
        count: :func:`~reach_jax.bench.opcount.count_ops` of the call that was timed (all lanes).
        ceilings: :func:`device_ceilings`.
        measured_s: run time of that call (s).
        lanes: the batch of the call, for the per-lane figures.

    Returns:
        JSON-ready dict: ``lanes, measured_s, flops, transcendentals, other,
        bytes_io``, their ``*_per_lane``, ``compute_floor_s,
        bandwidth_floor_s, floor_s, bound, measured_over_floor,
        achieved_flops_per_s`` ((flops + transcendentals) / measured_s),
        ``achieved_bytes_per_s`` and the two ceilings.
    """
    ops = count.flops + count.transcendentals + (count.other if include_other else 0)
    compute = ops / ceilings["matmul_flops_per_s"]
    bandwidth = count.bytes_io / ceilings["copy_bytes_per_s"]
    floor_s = max(compute, bandwidth)
    return {
        "lanes": lanes,
        "measured_s": measured_s,
        "flops": count.flops,
        "transcendentals": count.transcendentals,
        "other": count.other,
        "bytes_io": count.bytes_io,
        "flops_per_lane": count.flops / lanes,
        "transcendentals_per_lane": count.transcendentals / lanes,
        "other_per_lane": count.other / lanes,
        "bytes_per_lane": count.bytes_io / lanes,
        "include_other": include_other,
        "compute_floor_s": compute,
        "bandwidth_floor_s": bandwidth,
        "floor_s": floor_s,
        "bound": "compute" if compute >= bandwidth else "bandwidth",
        "measured_over_floor": measured_s / floor_s if floor_s > 0 else math.inf,
        "achieved_flops_per_s": (count.flops + count.transcendentals) / measured_s,
        "achieved_bytes_per_s": count.bytes_io / measured_s,
        "matmul_flops_per_s": ceilings["matmul_flops_per_s"],
        "copy_bytes_per_s": ceilings["copy_bytes_per_s"],
    }


def fmt_floor(name: str, d: dict) -> str:
    """One text line of a :func:`floor` dict."""
    return (
        f"  {name:<34} {d['flops_per_lane']:10.4g} flop + {d['transcendentals_per_lane']:.4g} transc "
        f"+ {d['other_per_lane']:.4g} other /lane  {d['bytes_per_lane']:8.4g} B/lane  "
        f"floor {d['floor_s'] * 1e3:10.4g} ms ({d['bound']})  measured {d['measured_s'] * 1e3:10.4g} ms  "
        f"= {d['measured_over_floor']:8.3g}× floor  {d['achieved_flops_per_s'] / 1e9:.3g} Gflop/s achieved"
    )
