"""Targets that are feasible by construction, for benchmarks, tests and notebooks."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from reach_jax.kinematics import shoulder_position
from reach_jax.robot import HumanoidModel


def reachable_targets(robot: HumanoidModel, n: int, seed: int = 0, hand: str = "right", l0=(0.35, 0.70)):
    """(targets (n, 3) m, l0 (n,) m), float64 NumPy, each feasible by construction.

    Θ* is drawn uniformly inside the pelvis bounds, a direction u uniformly on
    the sphere and a distance l0 uniformly in ``l0``; the target is
    T = P(Θ*) + l0·u (eq. 2.5), so ‖T − P(Θ)‖ = l0 has a solution inside the
    bounds. The *optimal* posture is usually not Θ*: it is the one nearest Θ0.
    """
    rng = np.random.default_rng(seed)
    lo, hi = np.asarray(robot.theta_min, np.float64), np.asarray(robot.theta_max, np.float64)
    theta = rng.uniform(lo, hi, size=(n, 3))
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    dist = rng.uniform(*l0, size=n)
    P = np.asarray(shoulder_position(jnp.asarray(theta), robot.astype(jnp.float32), hand), np.float64)
    return P + dist[:, None] * u, dist
