"""The inverted pendulum on a compliant joint (paper §3.1, eq. 3.1, 3.2, 3.4).

Corrected forms (docs/derivations.md#eq-31-pendulum and the sections after it): gravity
destabilises the pendulum, so

    m l² θ̈ = τ − b θ̇ + m g l θ,        τ = −K (θ − u_θ),          (3.1)

with θ the inclination (rad), u_θ = u / l the joint set point derived from the
COM reference position u (metres), K the stiffness (N·m/rad) and b the damping
(N·m·s/rad) of the compliance. With ZMP = l θ − (l²/g) θ̈ the output is

    ZMP = [K (θ − u_θ) + b θ̇] / (m g).                             (3.2)

reach_jax takes the COM reference u in **metres** as the input, so
B = [0, K/(m l³)]ᵀ and D = −K/(m g l); the state is x = [θ, θ̇] (rad, rad/s)
and the output the ZMP (metres). The transfer function (3.4, corrected) is

    ZMP/u = −(K/(m g l)) (s² − g/l) / (s² + (b/ml²) s + K/ml² − g/l).

Its zeros ±√(g/l) make the plant non-minimum phase. The paper's identified
low-frequency fit a / (s² + 2ξω_n s + ω_n²) reads K/ml² = a, b/ml² = 2ξω_n and
g/l = a − ω_n² (:func:`from_identified` and :func:`identified_fit`).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax._util.linalg import full_precision
from reach_jax.errors import InvalidParameterError

GRAVITY = 9.81
"""Standard gravity used throughout the balance package (m/s²)."""

PAPER_FIT = (38.33, 5.342, 0.07649)
"""(a, ω_n, ξ) identified on DRC-Hubo (paper, below eq. 3.4)."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PendulumParams:
    """Physical parameters of one plane's compliant pendulum (eq. 3.1).

    Attributes:
        K: stiffness of the compliant joint, N·m/rad.
        b: damping of the compliant joint, N·m·s/rad.
        m: pendulum (body) mass, kg.
        l: pivot-to-COM length, metres.
        g: gravity, m/s².
    """

    K: jax.Array
    b: jax.Array
    m: jax.Array
    l: jax.Array
    g: jax.Array

    @property
    def k_n(self) -> jax.Array:
        """K / (m l²), s⁻²."""
        return self.K / (self.m * self.l**2)

    @property
    def b_n(self) -> jax.Array:
        """b / (m l²), s⁻¹."""
        return self.b / (self.m * self.l**2)

    @property
    def g_n(self) -> jax.Array:
        """g / l, s⁻²."""
        return self.g / self.l


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class StateSpace:
    """A SISO linear system ẋ = A x + B u, y = C x + D u (or its discrete twin).

    Shapes: A (n, n), B (n,), C (n,), D (). ``dt`` is None for continuous time,
    else the sample time in seconds (static).
    """

    A: jax.Array
    B: jax.Array
    C: jax.Array
    D: jax.Array
    dt: float | None = dataclasses.field(default=None, metadata=dict(static=True))


def pendulum(K, b, m, l, g=GRAVITY) -> PendulumParams:
    """Build :class:`PendulumParams` from physical values; raise on bad values eagerly.

    Raises :class:`InvalidParameterError` if a value is not finite and positive
    (b may be 0), or if K ≤ m g l (the compliant joint could not hold the
    pendulum up: the open-loop plant would be unstable).
    """
    vals = {"K": K, "b": b, "m": m, "l": l, "g": g}
    out = {}
    for name, v in vals.items():
        if isinstance(v, jax.core.Tracer):
            out[name] = v
            continue
        a = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(a)) or np.any(a < 0) or (name != "b" and np.any(a == 0)):
            raise InvalidParameterError(f"pendulum parameter {name}={v!r} must be finite and positive")
        out[name] = v
    if not any(isinstance(v, jax.core.Tracer) for v in vals.values()):
        if np.any(np.asarray(K, float) <= np.asarray(m, float) * np.asarray(g, float) * np.asarray(l, float)):
            raise InvalidParameterError(
                f"K={K!r} N·m/rad must exceed m g l={float(np.max(np.asarray(m) * g * np.asarray(l))):.4g}: "
                "the compliant joint cannot hold the pendulum up"
            )
    return PendulumParams(**{k: jnp.asarray(v, dtype=float) for k, v in out.items()})


def from_identified(a=PAPER_FIT[0], wn=PAPER_FIT[1], xi=PAPER_FIT[2], m=48.0, g=GRAVITY) -> PendulumParams:
    """Back out (K, b, l) from the identified fit a / (s² + 2ξω_n s + ω_n²) (eq. 3.4).

    Derivation and the resulting numbers: docs/derivations.md#identified-fit.

    K/ml² = a, b/ml² = 2ξω_n, g/l = a − ω_n²; the mass m (kg) is not
    identifiable from the ZMP response and must be given. With the paper's fit
    l ≈ 1.0017 m, K ≈ 38.33 m l² and b ≈ 0.8172 m l².

    Raises :class:`InvalidParameterError` if a ≤ ω_n² (no positive g/l).
    """
    a, wn, xi, m = (float(v) for v in (a, wn, xi, m))
    if not (a > 0 and wn > 0 and xi >= 0 and m > 0):
        raise InvalidParameterError(f"identified fit a={a}, wn={wn}, xi={xi}, m={m} must be positive")
    if a <= wn**2:
        raise InvalidParameterError(f"a={a} must exceed ω_n²={wn**2:.4g} so that g/l = a − ω_n² is positive")
    l = g / (a - wn**2)
    return pendulum(K=a * m * l**2, b=2 * xi * wn * m * l**2, m=m, l=l, g=g)


def identified_fit(p: PendulumParams) -> tuple[jax.Array, jax.Array, jax.Array]:
    """(a, ω_n, ξ) of the low-frequency fit of eq. 3.4, the inverse of :func:`from_identified`."""
    wn = jnp.sqrt(p.k_n - p.g_n)
    return p.k_n, wn, p.b_n / (2 * wn)


def state_space(p: PendulumParams) -> StateSpace:
    """Continuous-time (A, B, C, D) of eq. 3.2 (corrected), input u = COM reference (m).

    Derivation: docs/derivations.md#eq-32-output-matrices.

    A = [[0, 1], [g/l − K/ml², −b/ml²]], B = [0, K/(m l³)], C = [K/mg, b/mg],
    D = −K/(m g l); output ZMP in metres.
    """
    z = jnp.zeros_like(p.K)
    A = jnp.stack([jnp.stack([z, jnp.ones_like(z)]), jnp.stack([p.g_n - p.k_n, -p.b_n])])
    B = jnp.stack([z, p.k_n / p.l])
    C = jnp.stack([p.K / (p.m * p.g), p.b / (p.m * p.g)])
    D = -p.K / (p.m * p.g * p.l)
    return StateSpace(A, B, C, D)


def transfer_function(p: PendulumParams) -> tuple[jax.Array, jax.Array]:
    """(num, den) of ZMP/u (eq. 3.4 corrected), coefficients in descending powers of s, shape (3,).

    Derivation: docs/derivations.md#eq-34-transfer-function.
    """
    gain = -p.K / (p.m * p.g * p.l)
    num = jnp.stack([gain, jnp.zeros_like(gain), -gain * p.g_n])
    den = jnp.stack([jnp.ones_like(gain), p.b_n, p.k_n - p.g_n])
    return num, den


def poles(p: PendulumParams) -> jax.Array:
    """The two open-loop poles (complex, (2,)), roots of s² + (b/ml²) s + K/ml² − g/l."""
    c1, c0 = p.b_n, p.k_n - p.g_n
    disc = (c1**2 - 4 * c0).astype(complex)
    r = jnp.sqrt(disc)
    return jnp.stack([(-c1 + r) / 2, (-c1 - r) / 2])


def zeros(p: PendulumParams) -> jax.Array:
    """The two zeros ±√(g/l) (real, (2,)); +√(g/l) is in the right half plane."""
    z = jnp.sqrt(p.g_n)
    return jnp.stack([z, -z])


def dc_gain(p: PendulumParams) -> jax.Array:
    """Steady-state ZMP per metre of COM reference: (K/ml²) / (K/ml² − g/l)."""
    return p.k_n / (p.k_n - p.g_n)


@full_precision
def discretize(ss: StateSpace, dt: float) -> StateSpace:
    """Zero-order-hold discretisation with sample time ``dt`` (s), via one matrix exponential.

    exp([[A, B], [0, 0]] dt) = [[A_d, B_d], [0, 1]]; C and D carry over. This is
    the form a digital controller running at 1/dt sees (input held between
    samples); differentiable in A and B.
    """
    if ss.dt is not None:
        raise InvalidParameterError("discretize expects a continuous-time system (dt=None)")
    if not dt > 0:
        raise InvalidParameterError(f"sample time dt={dt!r} must be positive")
    n = ss.A.shape[0]
    M = jnp.zeros((n + 1, n + 1), dtype=ss.A.dtype)
    M = M.at[:n, :n].set(ss.A).at[:n, n].set(ss.B)
    E = jax.scipy.linalg.expm(M * dt)
    return StateSpace(E[:n, :n], E[:n, n], ss.C, ss.D, dt=float(dt))
