"""The measured ZMP from the two feet's force/torque sensors (paper eq. 3.3, corrected).

Derivation: docs/derivations.md#eq-33-zmp-from-foot-sensors

    x_zmp = −τ_y / ΣF_z,   y_zmp = τ_x / ΣF_z,

with τ the total moment about the world origin of the ground reaction on the
robot: Σ_feet (τ_foot + OP_foot × f_foot). A MuJoCo force/torque sensor reads
the wrench the parent (the robot above the sensor) applies to the foot, in the
site frame, about the site; the reaction on the robot is its negative, rotated
into the world frame.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

MIN_NORMAL_FORCE = 1.0
"""Below this total normal force (N) the robot is treated as airborne and the ZMP is undefined."""


def zmp_from_sensors(forces: jax.Array, torques: jax.Array, positions: jax.Array, rotations: jax.Array):
    """ZMP (2,) in metres, world frame, and the total normal force ΣF_z (N) from F feet's sensors.

    Args:
        forces, torques: (F, 3) sensor readings (N, N·m) in each site's frame.
        positions: (F, 3) site positions OP_foot (m), world frame.
        rotations: (F, 3, 3) site orientations (site → world).

    Never raises: while ΣF_z < :data:`MIN_NORMAL_FORCE` the returned ZMP is 0
    (check the returned force).
    """
    f = -jnp.einsum("fij,fj->fi", rotations, forces)
    t = -jnp.einsum("fij,fj->fi", rotations, torques)
    moment = jnp.sum(t + jnp.cross(positions, f), axis=0)
    fz = jnp.sum(f[:, 2])
    ok = fz >= MIN_NORMAL_FORCE
    safe = jnp.where(ok, fz, 1.0)
    zmp = jnp.where(ok, jnp.stack([-moment[1], moment[0]]) / safe, 0.0)
    return zmp, fz


def sensor_readings(d, sensor_adr, sites):
    """The arguments of :func:`zmp_from_sensors` from an ``mjx.Data`` or a ``mujoco.MjData`` ``d``.

    ``sites``: (2,) the ids of the two feet's sensor sites; ``sensor_adr``: (4,) the sensordata addresses
    of the force and the torque at ``sites[0]``, then at ``sites[1]`` (each a 3-vector in its site's frame).
    NumPy in, NumPy out (a C MuJoCo loop stays on the host); JAX arrays in, JAX arrays out.
    """
    xp = np if isinstance(d.sensordata, np.ndarray) else jnp
    sd = xp.stack([d.sensordata[int(a) : int(a) + 3] for a in sensor_adr]).reshape(2, 2, 3)
    sites = np.asarray(sites)
    return sd[:, 0], sd[:, 1], d.site_xpos[sites], d.site_xmat[sites].reshape(2, 3, 3)


def zmp_at(d, sensor_adr, sites) -> tuple[jax.Array, jax.Array]:
    """Eq. 3.3 on ``d``'s foot sensors: the one ZMP reader of the pendulum and the humanoids.

    Returns the ZMP (2,) m and ΣF_z (N) as :func:`zmp_from_sensors`; the arguments as
    :func:`sensor_readings`.
    """
    return zmp_from_sensors(*sensor_readings(d, sensor_adr, sites))


def zmp_of_data(sim, d) -> tuple[jax.Array, jax.Array]:
    """Eq. 3.3 on an ``mjx.Data`` (or ``mujoco.MjData``) of a :class:`~reach_jax.balance.model.BalanceSim`."""
    return zmp_at(d, sim.ft_sensors, sim.ft_sites)


def polygon_margin(p, polygon):
    """Signed distance (m) of points ``p`` (..., 2) to the edges of a CCW convex ``polygon`` (K, 2): > 0
    inside. For an axis-aligned rectangle (:func:`rectangle`) the distances to its four edges' lines."""
    poly = jnp.asarray(polygon)
    a, b = poly, jnp.roll(poly, -1, axis=0)
    e = b - a
    n = jnp.stack([-e[:, 1], e[:, 0]], axis=-1) / jnp.linalg.norm(e, axis=-1, keepdims=True)
    d = jnp.einsum("kc,...kc->...k", n, jnp.asarray(p)[..., None, :] - a)
    return jnp.min(d, axis=-1)


def rectangle(x_min: float, x_max: float, y_min: float, y_max: float) -> np.ndarray:
    """The (4, 2) CCW corners of an axis-aligned rectangle, m (e.g. the pendulum's
    :meth:`~reach_jax.balance.model.BalanceModelSpec.support_polygon`)."""
    return np.array([[x_min, y_min], [x_max, y_min], [x_max, y_max], [x_min, y_max]], np.float64)
