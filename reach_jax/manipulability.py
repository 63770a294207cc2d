"""Arm manipulability MM = √det(J Jᵀ) (eq. 2.1), NaN-safe in value and gradient."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from reach_jax._util import linalg
from reach_jax._util.linalg import full_precision
from reach_jax.kinematics import arm_jacobian
from reach_jax.robot import ArmChain


def _floor(dtype) -> float:
    """Pivot floor whose inverse square is still finite (the VJP of 1/d is −1/d²)."""
    return 1e-18 if jnp.finfo(dtype).bits == 32 else 1e-150


@full_precision
def manipulability_from_jacobian(J: jax.Array) -> jax.Array:
    """√det(J Jᵀ) for a (6, n) Jacobian (eq. 2.1); units m³ for the arm (3 linear rows).

    det is the product of the LDLᵀ pivots of J Jᵀ with pivots floored at a
    tiny positive number, and the square root uses the double-``where`` trick,
    so both the value and the gradient are finite (zero) at singular poses.
    """
    rows = [J[i] for i in range(J.shape[0])]
    floor = _floor(J.dtype)
    _, d = linalg.ldl(linalg.gram(rows), floor=floor)
    det = d[0]
    for v in d[1:]:
        det = det * v
    ok = (det > floor) & jnp.all(jnp.stack(d) > floor)  # a floored pivot means rank-deficient: MM = 0
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, det, 1.0)), 0.0)


@full_precision
def manipulability(q: jax.Array, arm: ArmChain) -> jax.Array:
    """MM_a of eq. 2.1 at arm joints ``q`` (7,) radians; scalar."""
    return manipulability_from_jacobian(arm_jacobian(q, arm))


@full_precision
def log_manipulability_reg(q: jax.Array, arm: ArmChain, eps: float = 1e-3) -> jax.Array:
    """½ log det(J Jᵀ + eps² I): smooth everywhere, used as the ascent objective near singularities."""
    J = arm_jacobian(q, arm)
    rows = [J[i] for i in range(6)]
    g = linalg.gram(rows)
    g = [[g[i][j] + (eps**2 if i == j else 0.0) for j in range(6)] for i in range(6)]
    _, d = linalg.ldl(g, floor=_floor(J.dtype))
    return 0.5 * sum(jnp.log(v) for v in d)
