"""A humanoid's ZMP response to the balance command, identified by step responses (paper §3.1, eq. 3.4).

The cooperative controller of Fig. 10 is designed on a model of how the ZMP
answers the COM reference u (m). The paper identifies DRC-Hubo's response
and fits the compliant pendulum of eq. 3.1 to it; the one-joint model built
from the servo gains alone is far from a real robot (on the G1: ω_n 11.5
rad/s predicted, 7.5 measured, since the knee and hip servos are in series
with the ankle, and a lateral lean through the ankles alone moves the COM by
a fifth of the command).

Here each plane is identified in C MuJoCo on the standing robot: the set
points lean by u through :attr:`Lean.matrix` (ankle pitch for x; ankle roll
with the opposite hip roll for y, the legs' parallelogram), ±``amplitude``
steps, the ZMP measured by the sole sensors (eq. 3.3). The averaged, normalised
response is fitted by least squares (SciPy) with the pendulum's transfer
function of eq. 3.4 scaled by a gain c:

    ZMP/u = c · (−a/(a − ω_n²)) (s² − (a − ω_n²)) / (s² + 2ξω_n s + ω_n²),

so ``a`` = K/ml², g/l = a − ω_n² and c the fraction of the command the body
follows (1 for the ideal pendulum).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from reach_jax._util import mjx as _mjx
from reach_jax.balance.plant import StateSpace, from_identified, state_space
from reach_jax.balance.zmp import sensor_readings, zmp_from_sensors
from reach_jax.errors import InvalidParameterError


@dataclasses.dataclass(frozen=True)
class PlaneFit:
    """The fitted response of one plane (see the module docstring).

    Attributes:
        a: K/(m l²) (s⁻²). wn: natural frequency (rad/s). xi: damping ratio.
        gain: c, the share of the command the COM follows.
        rms: the fit's residual RMS over the response's RMS (0: exact).
        mass: the body mass the pendulum is given (kg; not identifiable from the ZMP).
    """

    a: float
    wn: float
    xi: float
    gain: float
    rms: float
    mass: float

    def state_space(self) -> StateSpace:
        """Continuous (A, B, C, D) with the state [θ, θ̇] of eq. 3.2, input u (m), output ZMP (m)."""
        ss = state_space(from_identified(self.a, self.wn, self.xi, self.mass))
        return StateSpace(ss.A, ss.B * self.gain, ss.C, ss.D * self.gain)

    @property
    def feedthrough(self) -> float:
        """D: the ZMP's immediate jump per metre of command (m/m; negative: non-minimum phase)."""
        return -self.gain * self.a / (self.a - self.wn**2)


@dataclasses.dataclass(frozen=True)
class Lean:
    """How the COM reference reaches the joints: ``ctrl += matrix @ u`` (rad per m; (nu, 2)).

    Sagittal: both ankle pitches, so that the body leans by u_x / l forward. Lateral: both
    ankle rolls lean it by u_y / l to the left, and both hip rolls turn the other way, so the
    legs lean as a parallelogram with the feet and the pelvis level. ``l`` is the COM's height
    above the ankles (m).
    """

    matrix: np.ndarray
    l: float


def lean(m: mujoco.MjModel, d: mujoco.MjData, pitch_act, roll_act, hip_roll_act, l: float) -> Lean:
    """The :class:`Lean` of actuator indices ``pitch_act``, ``roll_act`` and ``hip_roll_act`` (may be empty).

    Signs from the joints' world axes in ``d`` (after ``mj_kinematics``): with the foot held,
    a joint angle step δ about axis a turns the body above it by −δ a, which moves a point
    straight above by −δ (a × ẑ) l. (On the G1: ankle pitch −u_x/l, ankle roll +u_y/l,
    hip roll −u_y/l.)
    """
    M = np.zeros((m.nu, 2))
    up = np.array([0.0, 0.0, 1.0])
    for plane, acts, flip in ((0, pitch_act, 1.0), (1, roll_act, 1.0), (1, hip_roll_act, -1.0)):
        for a in np.asarray(acts, int):
            move = -np.cross(d.xaxis[m.actuator_trnid[a, 0]], up)[plane]
            if abs(move) < 0.5:
                raise InvalidParameterError(f"actuator {a}'s joint does not lean the body in plane {plane}")
            M[a, plane] = flip * np.sign(move) / l
    return Lean(M, float(l))


def step_responses(m, qpos0, ctrl0, lean_: Lean, sensor_adr, foot_sites, amplitude=0.01, settle=1.0, duration=2.5):
    """ZMP responses (2 planes, 2 signs, steps) to COM-reference steps of ±``amplitude`` m, in C MuJoCo.

    The robot stands ``settle`` s at the set points ``ctrl0`` from ``qpos0``, then the step starts.
    Returns ``(t (n,), y (2, 2, n))``: y the ZMP change (m) in the plane stepped, per unit command.
    """
    zf = _mjx.jit(zmp_from_sensors)
    feet = np.asarray(foot_sites)
    dt = float(m.opt.timestep)
    n_settle, n = int(round(settle / dt)), int(round(duration / dt))

    def zmp(d):
        z, _ = zf(*sensor_readings(d, sensor_adr, feet))
        return np.asarray(z, np.float64)

    d = mujoco.MjData(m)
    d.qpos[:] = qpos0
    d.ctrl[:] = ctrl0
    mujoco.mj_forward(m, d)
    for _ in range(n_settle):
        mujoco.mj_step(m, d)
    base = mujoco.MjData(m)
    mujoco.mj_copyData(base, m, d)
    y = np.zeros((2, 2, n))
    for plane in range(2):
        for j, sign in enumerate((1.0, -1.0)):
            mujoco.mj_copyData(d, m, base)
            z0 = zmp(d)[plane]
            u = np.zeros(2)
            u[plane] = sign * amplitude
            d.ctrl[:] = ctrl0 + lean_.matrix @ u
            for k in range(n):
                mujoco.mj_step(m, d)
                y[plane, j, k] = (zmp(d)[plane] - z0) / (sign * amplitude)
    return np.arange(1, n + 1) * dt, y


def _model_step(p, t):
    import scipy.signal

    a, wn, xi, c = p
    gl = a - wn**2
    num = c * (-a / gl) * np.array([1.0, 0.0, -gl])
    # scipy.signal.step starts the step at T[0]: prepend the step time 0
    _, y = scipy.signal.step((num, np.array([1.0, 2 * xi * wn, wn**2])), T=np.concatenate([[0.0], t]))
    return y[1:]


def fit_plane(t: np.ndarray, y: np.ndarray, mass: float) -> PlaneFit:
    """Least-squares fit of the scaled pendulum step response (module docstring) to ``y`` (n,) at ``t`` (n,) s."""
    import scipy.optimize

    if not np.all(np.isfinite(y)):
        raise InvalidParameterError("the step response is not finite: the robot fell while being identified")
    best = None
    for wn0 in (4.0, 8.0, 14.0):
        r = scipy.optimize.least_squares(
            lambda p: _model_step(p, t) - y,
            [1.5 * wn0**2, wn0, 0.1, 1.0],
            bounds=([0.1, 0.5, 0.0, 0.05], [1e4, 60.0, 2.0, 5.0]),
        )
        if r.x[0] > r.x[1] ** 2 and (best is None or r.cost < best.cost):
            best = r
    if best is None:
        raise InvalidParameterError("no stable pendulum fits the step response (a ≤ ω_n² in every start)")
    a, wn, xi, c = (float(v) for v in best.x)
    rms = float(np.sqrt(np.mean(best.fun**2)) / np.sqrt(np.mean(y**2)))
    return PlaneFit(a=a, wn=wn, xi=xi, gain=c, rms=rms, mass=float(mass))


def identify(m, qpos0, ctrl0, lean_: Lean, sensor_adr, foot_sites, mass: float, amplitude: float = 0.01):
    """(sagittal, lateral) :class:`PlaneFit` of the robot standing at ``qpos0`` (see the module docstring).

    The fit is to the mean of the +/− step responses (the response is mildly asymmetric: heel and toe).
    """
    t, y = step_responses(m, qpos0, ctrl0, lean_, sensor_adr, foot_sites, amplitude)
    return tuple(fit_plane(t, y[p].mean(axis=0), mass) for p in range(2))


def discrete_plants(fits, dt: float) -> StateSpace:
    """Both planes' ZOH-discretised plants stacked on a leading axis of 2."""
    from reach_jax.balance.plant import discretize

    ds = [discretize(f.state_space(), dt) for f in fits]
    return jax.tree.map(lambda *xs: jnp.stack(xs), *ds)
