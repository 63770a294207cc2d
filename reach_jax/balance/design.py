"""Gain design for the damping controller and its observer (paper §3.2, Fig. 9–10).

The paper moves the plant's two lightly damped poles to the left by state
feedback u = −K x̂ ("pole placement") on an estimated state x̂. reach_jax
writes Ackermann's formula in JAX so the gains are differentiable in the pole
locations, which the gradient tuner (:mod:`reach_jax.balance.tune`) needs.

All designs here are digital: continuous-time pole targets s_i map to
z_i = exp(s_i dt) for the controller's sample time dt, and the gains are
placed on the zero-order-hold plant (:func:`reach_jax.balance.plant.discretize`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax._util.linalg import full_precision
from reach_jax.balance.plant import StateSpace
from reach_jax.errors import InvalidParameterError


def second_order_poles(wn, zeta) -> jax.Array:
    """The pole pair of s² + 2ζω_n s + ω_n² (complex, (2,)); ζ ≥ 1 gives two real poles."""
    wn = jnp.asarray(wn)
    zeta = jnp.asarray(zeta)
    disc = (zeta**2 - 1).astype(complex)
    r = wn * jnp.sqrt(disc)
    return jnp.stack([-zeta * wn + r, -zeta * wn - r])


def _cos_sqrt(y: jax.Array) -> jax.Array:
    """cos(√y) for y ≥ 0 and cosh(√−y) for y < 0: one entire function of y, smooth through 0.

    A Taylor series near 0 (|y| < 0.1: 7 terms, error < 1e-16) and the two
    branches with guarded square roots elsewhere, so that neither the value
    nor any derivative is NaN at y = 0 (where √y has an infinite derivative).
    """
    small = jnp.abs(y) < 0.1
    ys = jnp.where(small, y, 0.0)
    series = jnp.zeros_like(ys)
    term = jnp.ones_like(ys)
    for k in range(7):
        series = series + term
        term = term * (-ys) / ((2 * k + 1) * (2 * k + 2))
    yp = jnp.where(~small & (y > 0), y, 1.0)
    yn = jnp.where(~small & (y < 0), -y, 1.0)
    big = jnp.where(y > 0, jnp.cos(jnp.sqrt(yp)), jnp.cosh(jnp.sqrt(yn)))
    return jnp.where(small, series, big)


def char_poly_z(wn, zeta, dt: float) -> jax.Array:
    """Monic z-domain polynomial [1, c1, c0] whose roots are exp(s dt) for the pair of (ω_n, ζ).

    c1 = −2 e^{−ζω dt} cos(ω dt √(1−ζ²)), c0 = e^{−2ζω dt}; for ζ > 1 the cosine
    of an imaginary argument is a cosh. Written as one real function of
    (1 − ζ²)(ω dt)² (:func:`_cos_sqrt`), so it differentiates smoothly through ζ = 1.
    """
    wn = jnp.asarray(wn)
    zeta = jnp.asarray(zeta)
    r = jnp.exp(-zeta * wn * dt)
    c = _cos_sqrt((1.0 - zeta**2) * (wn * dt) ** 2)
    return jnp.stack([jnp.ones_like(r), -2 * r * c, r**2])


@full_precision
def ackermann(A: jax.Array, B: jax.Array, char_poly: jax.Array) -> jax.Array:
    """State-feedback row K (n,) with eig(A − B Kᵀ) the roots of ``char_poly`` (Ackermann's formula).

    K = e_nᵀ 𝒞⁻¹ φ(A), 𝒞 = [B, AB, …, A^{n−1}B], φ(A) = Σ_k c_k A^{n−k} for
    the monic polynomial c = [1, c_1, …, c_n]. Single-input only. Shapes:
    A (n, n), B (n,), char_poly (n+1,). Differentiable in all three; an
    uncontrollable pair gives a singular 𝒞 and non-finite gains (checked by the
    eager :func:`reach_jax.balance.controller.design_gains`).
    """
    n = A.shape[0]
    cols = [B]
    for _ in range(n - 1):
        cols.append(A @ cols[-1])
    ctrb = jnp.stack(cols, axis=1)
    phi = jnp.zeros_like(A)
    Ak = jnp.eye(n, dtype=A.dtype)
    for k in range(n, -1, -1):  # Ak = A^{n-k}
        phi = phi + char_poly[k] * Ak
        Ak = Ak @ A
    e_n = jnp.zeros((n,), dtype=A.dtype).at[n - 1].set(1.0)
    row = jnp.linalg.solve(ctrb.T, e_n)
    return row @ phi


@full_precision
def state_feedback_gain(plant_d: StateSpace, wn, zeta) -> jax.Array:
    """K (n,) placing the closed-loop poles of (A_d − B_d K) at exp(s dt) of the (ω_n, ζ) pair."""
    return ackermann(plant_d.A, plant_d.B, char_poly_z(wn, zeta, plant_d.dt))


@full_precision
def observer_gain(plant_d: StateSpace, wn, zeta) -> jax.Array:
    """L (n,) placing the observer poles of (A_d − L C) at exp(s dt) of the (ω_n, ζ) pair (duality)."""
    return ackermann(plant_d.A.T, plant_d.C, char_poly_z(wn, zeta, plant_d.dt))


def lqr_integral(plant_d: StateSpace, q_zmp: float = 1e4, q_int: float = 1e4, q_rate: float = 0.0, r: float = 1.0):
    """Discrete LQR for the plant augmented with the ZMP integral (python-control ``dlqr``), eager.

    Augmented state ξ = [x, z], z_{k+1} = z_k + dt (C x_k + D u_k); cost
    Σ q_zmp·ZMP² + q_int·z² + q_rate·θ̇² + r·u². Returns (K (n,), ki) for the
    control law u = −K x − ki z, i.e. the controller of Fig. 10 with the PI
    compensator's proportional gain 0 and integral gain ki. Needs the
    ``control`` package (a dependency of reach_jax).
    """
    import control

    A, B, C, D, dt = (np.asarray(v, dtype=float) for v in (plant_d.A, plant_d.B, plant_d.C, plant_d.D, plant_d.dt))
    n = A.shape[0]
    Aa = np.zeros((n + 1, n + 1))
    Aa[:n, :n] = A
    Aa[n, :n] = dt * C
    Aa[n, n] = 1.0
    Ba = np.concatenate([B, [dt * float(D)]])[:, None]
    Cz = np.concatenate([C, [0.0]])
    Q = q_zmp * np.outer(Cz, Cz) + np.diag([0.0] * (n - 1) + [q_rate] + [q_int])
    N = q_zmp * float(D) * Cz[:, None]
    Rm = np.array([[r + q_zmp * float(D) ** 2]])
    if not np.all(np.isfinite(Q)) or r <= 0:
        raise InvalidParameterError("LQR weights must be finite and r > 0")
    Ka, _, _ = control.dlqr(Aa, Ba, Q, Rm, N)
    Ka = np.asarray(Ka).ravel()
    return Ka[:n], Ka[n]
