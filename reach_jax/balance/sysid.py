"""System identification of the compliant pendulum from a frequency sweep (paper §3.2, eq. 3.4).

The paper identifies ZMP/u by a frequency-response test on the robot. Here the
MJX model is excited open loop (controller off) with a logarithmic chirp of the
COM reference u in one plane at a time, the ZMP is measured from the foot
sensors (eq. 3.3), the frequency response H(jω) = Y/U is taken from the DFT of the whole record,
and the structure of eq. 3.4 (corrected),

    H(s) ≈ (n₂ s² + n₁ s + n₀) / (s² + d₁ s + d₀),

is fitted by linear least squares (Levy, then Sanathanan–Koerner reweighting;
``jnp.linalg.lstsq``). The paper's numbers follow: a = n₀ (the low-frequency
fit a/(s² + 2ξω_n s + ω_n²) has the same DC gain a/ω_n²), ω_n² = d₀,
2ξω_n = d₁; with the corrected model K/ml² = a, b/ml² = 2ξω_n,
g/l = a − ω_n², and the zeros ±√(−n₀/n₂) estimate √(g/l) independently.
n₁ absorbs the sampling delay of the digital loop (ideally 0).

An equation-error (ARX) fit in the time domain was tried first and rejected:
at a 4 ms sample time the information sits in second differences of the ZMP
that are smaller than the contact chatter, which biased the fit (figures:
benchmarks/RESULTS.md, Why the defaults); the frequency-domain fit averages
the chatter out.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax._util import mjx as _mjx
from reach_jax.balance.model import BalanceSim
from reach_jax.balance.rollout import initial_data, physics_step
from reach_jax.balance.zmp import zmp_of_data
from reach_jax.errors import InvalidParameterError


@dataclasses.dataclass(frozen=True)
class Identified:
    """Identified parameters of one plane (floats). Units: a, k_n, g_n in s⁻², ω_n in rad/s, b_n in s⁻¹."""

    plane: str
    a: float
    wn: float
    xi: float
    k_n: float
    b_n: float
    g_n: float
    zero: float
    dc_gain: float
    fit_rms: float

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


def log_chirp(t: jax.Array, f0: float, f1: float, duration: float, amplitude: float) -> jax.Array:
    """A logarithmic sine sweep from f0 to f1 Hz over ``duration`` s, zero afterwards (metres)."""
    k = jnp.log(f1 / f0) / duration
    phase = 2 * jnp.pi * f0 * (jnp.exp(k * t) - 1) / k
    return jnp.where(t < duration, amplitude * jnp.sin(phase), 0.0)


def sweep_response(sim: BalanceSim, mx, u: jax.Array) -> jax.Array:
    """Open-loop response: COM reference sequence ``u`` (T, 2) in metres → measured ZMP (T, 2).

    ``y[k]`` is measured by the physics step that applied ``u[k]`` (so the ZMP
    feedthrough D u_k is aligned with its input). One sample per physics step. Pure; jit it.
    """
    d0 = initial_data(sim, mx)
    dtype = d0.qpos.dtype
    zero = jnp.zeros((3,), dtype)
    l = jnp.asarray(sim.spec.l, dtype)

    def step(d, uk):
        d = physics_step(sim, mx, d, (uk / l).astype(dtype), zero)
        return d, zmp_of_data(sim, d)[0]

    _, y = jax.lax.scan(step, d0, u.astype(dtype))
    return y


def frequency_response(u: jax.Array, y: jax.Array, dt: float, f_lo: float, f_hi: float, n_bins: int = 200):
    """Empirical H(jω) = Y(jω)/U(jω) from the DFT of a full record (rest → rest), on ``n_bins`` bins in [f_lo, f_hi] Hz.

    Returns (ω (n,) rad/s, H (n,) complex). The record must start at rest and
    ring down to rest, so that the DFT ratio is the system's response.
    Bins are picked log-spaced among the DFT frequencies.
    """
    n = u.shape[0]
    U = jnp.fft.rfft(u)
    Y = jnp.fft.rfft(y)
    f = np.fft.rfftfreq(n, dt)
    want = np.geomspace(f_lo, f_hi, n_bins)
    idx = np.unique(np.clip(np.searchsorted(f, want), 1, len(f) - 1))
    return jnp.asarray(2 * np.pi * f[idx]), Y[idx] / U[idx]


def fit_transfer_function(w: jax.Array, H: jax.Array, n_iter: int = 8):
    """Least-squares fit of H(jω) by (n₂s² + n₁s + n₀)/(s² + d₁s + d₀) (eq. 3.4's structure plus a free n₁).

    Levy's linearisation N(s) − H·(d₁s + d₀) = H·s², refined by
    Sanathanan–Koerner iterations that divide each equation by the previous
    |D(jω)| (removing Levy's bias toward high frequencies). Linear least
    squares in JAX (``jnp.linalg.lstsq``). Returns (num (3,), den (3,) monic,
    relative rms misfit).
    """
    s = 1j * w

    def solve(weight):
        cols = [s**2, s, jnp.ones_like(s), -H * s, -H]
        Mc = jnp.stack(cols, axis=1) * weight[:, None]
        rhs = H * s**2 * weight
        M = jnp.concatenate([Mc.real, Mc.imag])
        r = jnp.concatenate([rhs.real, rhs.imag])
        scale = jnp.maximum(jnp.max(jnp.abs(M), axis=0), 1e-30)
        th, *_ = jnp.linalg.lstsq(M / scale, r)
        return th / scale

    weight = jnp.ones_like(w)
    th = solve(weight)
    for _ in range(n_iter):
        D = s**2 + th[3] * s + th[4]
        th = solve(1.0 / jnp.abs(D))
    num = th[:3]
    den = jnp.stack([jnp.ones_like(th[3]), th[3], th[4]])
    fit = (num[0] * s**2 + num[1] * s + num[2]) / (s**2 + den[1] * s + den[2])
    misfit = jnp.sqrt(jnp.mean(jnp.abs(fit - H) ** 2) / jnp.mean(jnp.abs(H) ** 2))
    return num, den, misfit


@functools.partial(_mjx.jit, static_argnames=("sim",))
def _sweep_both(sim, mx, u):
    return jax.vmap(lambda uu: sweep_response(sim, mx, uu))(u)


def identify(
    sim: BalanceSim,
    duration: float = 20.0,
    f0: float = 0.2,
    f1: float = 4.0,
    amplitude: float = 0.002,
    settle: float = 2.0,
) -> tuple[Identified, Identified]:
    """Identify eq. 3.4 for the sagittal and the lateral plane of ``sim`` from two chirp experiments.

    Each plane is swept alone (the other's reference stays 0) for ``duration``
    s from ``f0`` to ``f1`` Hz at ``amplitude`` metres of COM reference, then
    left to ring down for ``settle`` s. ``amplitude`` must keep the ZMP inside
    the feet at resonance (the resonance gain is about 1/(2ξ) times the DC gain).
    """
    for name, v in (("duration", duration), ("f0", f0), ("f1", f1), ("amplitude", amplitude)):
        if not (np.isfinite(v) and v > 0):
            raise InvalidParameterError(f"identify: {name}={v!r} must be positive")
    if f1 <= f0 or f1 >= 0.25 / sim.dt:
        raise InvalidParameterError(f"identify: need f0 < f1 < {0.25 / sim.dt:g} Hz (a quarter of the sample rate)")
    n = int(round((duration + settle) / sim.dt))
    t = jnp.arange(n) * sim.dt
    c = log_chirp(t, f0, f1, duration, amplitude)
    u = jnp.stack([jnp.stack([c, 0 * c], -1), jnp.stack([0 * c, c], -1)])
    y = np.asarray(_sweep_both(sim, sim.mjx_model, u))
    out = []
    for p, plane in enumerate(("sagittal", "lateral")):
        w, H = frequency_response(jnp.asarray(u[p, :, p]), jnp.asarray(y[p, :, p]), sim.dt, 1.5 * f0, 0.8 * f1)
        num, den, misfit = (np.asarray(v) for v in fit_transfer_function(w, H))
        wn = float(np.sqrt(den[2]))
        xi = float(den[1] / (2 * wn))
        a = float(num[2])
        out.append(
            Identified(
                plane=plane,
                a=a,
                wn=wn,
                xi=xi,
                k_n=a,
                b_n=float(den[1]),
                g_n=a - wn**2,
                zero=float(np.sqrt(max(-num[2] / num[0], 0.0))) if num[0] != 0 else float("nan"),
                dc_gain=a / wn**2,
                fit_rms=float(misfit),
            )
        )
    return tuple(out)
