"""Batches split over several devices with JAX's own machinery (``jax.sharding``), padded invisibly.

reach_jax's batched entry points (:func:`reach_jax.solve_pelvis`,
:func:`reach_jax.select_postures`, :func:`reach_jax.table.build_table`,
:func:`reach_jax.balance.rollout.rollout`) take ``devices=``:

- ``None`` (default): the default device, as before;
- ``"all"``: every local device (``jax.local_devices()``);
- an ``int`` k: the first k local devices;
- a sequence of ``jax.Device`` or a one-axis ``jax.sharding.Mesh``.

The batch axis (axis 0 of every per-lane input) is split over a one-axis
mesh (:data:`BATCH_AXIS`) by ``jax.shard_map``; everything else (the robot,
the table, the model) reaches every device whole. Each device runs the
batched function on its own lanes, and since no lane reads another, each
computes exactly what one device would for those lanes. A batch
not divisible by the device count is padded with copies of lane 0, and the
padding is cut from every output, so results come back in the caller's order
and shape. Several hosts: call ``jax.distributed.initialize()`` first and pass
a mesh over the global devices.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from reach_jax.errors import InvalidParameterError

BATCH_AXIS = "batch"
"""Name of the mesh axis the batch is split over."""

Devices = None | str | int | Sequence | Mesh


def resolve_devices(devices: Devices) -> tuple | None:
    """The devices ``devices`` names (see the module docstring), or None for the default device.

    Raises :class:`InvalidParameterError` for an unknown name, a count out of range, or a mesh of
    more than one axis.
    """
    if devices is None:
        return None
    local = jax.local_devices()
    if isinstance(devices, Mesh):
        if len(devices.axis_names) != 1:
            raise InvalidParameterError(f"expected a one-axis mesh, got axes {devices.axis_names}")
        return tuple(devices.devices.flat)
    if isinstance(devices, str):
        if devices != "all":
            raise InvalidParameterError(f"devices={devices!r}: expected 'all', a count, devices or a mesh")
        return tuple(local)
    if isinstance(devices, (int, np.integer)) and not isinstance(devices, bool):
        if not 1 <= int(devices) <= len(local):
            raise InvalidParameterError(f"devices={devices}: this process has {len(local)} local device(s)")
        return tuple(local[: int(devices)])
    if isinstance(devices, Sequence) and devices and all(isinstance(d, jax.Device) for d in devices):
        return tuple(devices)
    raise InvalidParameterError(f"devices={devices!r}: expected None, 'all', a count, devices or a mesh")


def batch_mesh(devices: tuple) -> Mesh:
    """The one-axis mesh over ``devices``."""
    return Mesh(np.asarray(devices, dtype=object), (BATCH_AXIS,))


def padded_size(n: int, k: int) -> int:
    """The smallest multiple of ``k`` that holds ``n`` lanes (at least ``k``)."""
    return max(k, -(-n // k) * k)


def _pad(x, m: int):
    n = x.shape[0]
    if n == m:
        return x
    return jax.numpy.concatenate([x, jax.numpy.repeat(x[:1], m - n, axis=0)], axis=0)


_COMPILED: dict = {}
_CACHE_SIZE = 32


def _key_part(x):
    """Hashable values by value; arrays and unhashable pytrees (models, tables) by identity."""
    if isinstance(x, (jax.Array, np.ndarray)):
        return ("id", id(x))
    try:
        hash(x)
    except TypeError:
        return ("id", id(x))
    return ("value", x)


def _sharded(fn, devs: tuple, n_batched: int, treedef, is_array: tuple, static: tuple):
    """``jit(shard_map(fn))`` over ``devs``, cached (the entry holds ``static``, so that ids stay unique).

    The array leaves of ``rest`` are arguments (replicated), as in the plain jitted call: closed over,
    they became constants that XLA folded, which changed float64 results in the last bits.
    """
    key = (fn, devs, n_batched, treedef, is_array, tuple(_key_part(x) for x in static))
    hit = _COMPILED.get(key)
    if hit is None:

        def local(batched, arrays):
            it = iter(arrays)
            rest = jax.tree.unflatten(treedef, [next(it) if a else x for a, x in zip(is_array, static)])
            return fn(*batched, *rest)

        lanes, whole = PartitionSpec(BATCH_AXIS), PartitionSpec()
        # check_vma off: scans and loops start from unbatched constants, which the varying-axes check rejects
        sm = jax.shard_map(local, mesh=batch_mesh(devs), in_specs=(lanes, whole), out_specs=lanes, check_vma=False)
        if len(_COMPILED) >= _CACHE_SIZE:
            _COMPILED.pop(next(iter(_COMPILED)))
        _COMPILED[key] = hit = (static, jax.jit(sm))
    return hit[1]


def call(fn, batched: Sequence, rest: Sequence = (), devices: Devices = None):
    """``fn(*batched, *rest)`` with every array of ``batched`` split over ``devices`` along axis 0.

    ``batched`` holds arrays (or pytrees of arrays) with the same leading size N; ``rest`` (the robot,
    the table, static settings) reaches every device whole. With ``devices=None`` this is the plain
    call. Otherwise each device runs ``fn`` on its own lanes (``jax.shard_map``): the program a single
    device would run for a batch of that size, so a lane's result does not depend on the device count.
    The outputs' leading axis is cut back to N.
    """
    devs = resolve_devices(devices)
    if devs is None:
        return fn(*batched, *rest)
    n = int(jax.tree.leaves(batched)[0].shape[0])
    m = padded_size(n, len(devs))
    mesh = batch_mesh(devs)
    lanes, whole = NamedSharding(mesh, PartitionSpec(BATCH_AXIS)), NamedSharding(mesh, PartitionSpec())
    # placed explicitly: inputs committed to one device (a previous result) would clash with the mesh
    padded = [jax.tree.map(lambda x: jax.device_put(_pad(jax.numpy.asarray(x), m), lanes), b) for b in batched]
    leaves, treedef = jax.tree.flatten(tuple(rest))
    is_array = tuple(isinstance(x, (jax.Array, np.ndarray)) for x in leaves)
    static = tuple(None if a else x for a, x in zip(is_array, leaves))
    arrays = [jax.device_put(x, whole) for a, x in zip(is_array, leaves) if a]
    out = _sharded(fn, devs, len(padded), treedef, is_array, static)(padded, arrays)
    return jax.tree.map(lambda x: x[:n], out)
