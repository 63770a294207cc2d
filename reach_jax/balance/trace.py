"""The one log of a balance rollout, the pendulum's (:mod:`reach_jax.balance.rollout`) and a humanoid's
removal (:mod:`reach_jax.humanoid.sequence`) alike.

Every rollout logs the balance channels; a removal also logs its scene (the box, the grasp, the pelvis
and the joints), which the pendulum leaves ``None``.
"""

from __future__ import annotations

import dataclasses

import jax


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Trace:
    """What a rollout logs at every control tick (leading axes: lanes where batched, then T ticks).

    Attributes:
        t: (T,) time of the measurement, s.
        zmp: (T, 2) ZMP from the soles' force/torque sensors (eq. 3.3), noise-free, m, world frame; 0
            where the feet carry less than :data:`~reach_jax.balance.zmp.MIN_NORMAL_FORCE` (check ``fz``).
        u: (T, 2) COM reference commanded by the controller (Fig. 10), m.
        fz: (T,) total normal force on the feet, N.
        margin: (T,) signed distance of ``zmp`` inside the support polygon
            (:func:`~reach_jax.balance.zmp.polygon_margin`), m: > 0 inside.
        foot_lift: (T,) highest sole corner above its rest height, m.
        slip: (T,) horizontal drift of the feet from rest, m.
        force: (T, 3) external force on the hand, N: the pendulum's push, a removal's grasp reaction.
        box: (T, 3) the box's position, m, world frame (a removal; else None).
        grip: (T,) grasp gate in [0, 1] (a removal; else None).
        pelvis_z: (T,) root height, m (a removal; else None).
        qpos: (T, nq) the simulated joint positions, for pictures (a removal; else None).
    """

    t: jax.Array
    zmp: jax.Array
    u: jax.Array
    fz: jax.Array
    margin: jax.Array
    foot_lift: jax.Array
    slip: jax.Array
    force: jax.Array
    box: jax.Array | None = None
    grip: jax.Array | None = None
    pelvis_z: jax.Array | None = None
    qpos: jax.Array | None = None
