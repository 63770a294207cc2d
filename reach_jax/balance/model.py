"""The balance plant in MuJoCo: two feet on a floor, a compliant ankle per plane, the body mass at height l.

The MJCF is generated in code from a :class:`BalanceModelSpec` (paper §3.1,
Fig. 8). Tree::

    world ─ floor (plane)
      └ base (free joint; its sole plane at z = 0, origin midway between the feet)
          ├ foot_r, foot_l (welded to base; 4 contact spheres at the sole corners;
          │                 a force/torque sensor site at the sole centre)
          └ body (hinge "pitch" about +y, hinge "roll" about −x, both through the
                  origin on the floor; the mass m at height l; the "hand" site)

The compliant joint of eq. 3.1 is the hinge's damping b plus a position servo
of gain K: its torque is −K(θ − u_θ) with the set point u_θ = u / l, so the COM
reference u (metres) enters exactly as on a high-gain position-controlled
robot. A positive angle in either plane moves the COM toward +x (sagittal) or
+y (lateral). Contact spheres at the corners rather than one box per foot:
gradients through a box foot broke when contact changed (MJX notes).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from reach_jax._util import mjx as _mjx
from reach_jax.balance.plant import GRAVITY, PendulumParams, from_identified, pendulum
from reach_jax.errors import InvalidParameterError, ShapeError

import_mjx = _mjx.mjx  # the one place mujoco.mjx is imported (keeps --json stdout clean)

BASE_MASS = 0.2
"""Mass of the base that carries the feet and the body's hinges, kg: above the soles' sensors, as the body is."""


@dataclasses.dataclass(frozen=True)
class BalanceModelSpec:
    """Geometry, masses and compliance of the balance model (SI units; static, hashable).

    Attributes:
        m: body (pendulum) mass, kg; l: pivot-to-COM height, m.
        K: (sagittal, lateral) stiffness, N·m/rad; b: (sagittal, lateral) damping, N·m·s/rad.
        foot_front, foot_back: sole extent ahead of / behind the ankle, m.
        foot_width: sole width, m; stance_width: distance between the foot centres, m.
        foot_mass: kg per foot (below the F/T sensors, so invisible to the measured ZMP).
        hand: hand point in the body frame at θ = 0, m (x forward, y left, z up from the pivot).
        body_inertia: principal inertia of the body about its COM, kg·m² (small: a point mass).
        dt: physics time step, s. The contacts' own dissipation biases the identified ξ, the
            more the longer the step and the contact time constant (figures: benchmarks/RESULTS.md,
            Why the defaults).
        sphere_radius: radius of the sole contact spheres, m; friction: sliding friction.
        contact_timeconst: MuJoCo contact time constant (solref), s, at least 2·dt. The
            soft contacts add a rotational compliance under the feet in series with K;
            stiff contacts keep it below ~1 % of the ankle compliance.
        iterations, ls_iterations: MuJoCo constraint-solver budget (Newton).
        cone: friction cone. "pyramidal" (default): forward-mode tangents through
            ``mjx.step`` are finite; with "elliptic" they were NaN from the first step
            (the cone's norm at zero tangential force), although its ξ bias is smaller.
    """

    m: float = 48.0
    l: float = 1.0017
    K: tuple[float, float] = (1846.21, 1846.21)
    b: tuple[float, float] = (39.363, 39.363)
    foot_front: float = 0.14
    foot_back: float = 0.08
    foot_width: float = 0.14
    stance_width: float = 0.20
    foot_mass: float = 5.0
    hand: tuple[float, float, float] = (0.40, -0.25, 1.0)
    body_inertia: float = 0.01
    dt: float = 0.002
    sphere_radius: float = 0.005
    friction: float = 1.0
    contact_timeconst: float = 0.004
    contact_dampratio: float = 1.0
    cone: str = "pyramidal"
    iterations: int = 4
    ls_iterations: int = 8
    g: float = GRAVITY

    def plant(self, plane: int) -> PendulumParams:
        """The eq. 3.1 parameters this model was built with, for plane 0 (sagittal) or 1 (lateral)."""
        return pendulum(K=self.K[plane], b=self.b[plane], m=self.m, l=self.l, g=self.g)

    def support_polygon(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the rectangle spanned by both soles, m (world frame at rest)."""
        half_y = 0.5 * self.stance_width + 0.5 * self.foot_width
        return (-self.foot_back, self.foot_front, -half_y, half_y)

    def validate(self) -> BalanceModelSpec:
        for name in ("m", "l", "foot_front", "foot_back", "foot_width", "foot_mass", "dt", "sphere_radius"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise InvalidParameterError(f"BalanceModelSpec.{name}={v!r} must be finite and positive")
        if self.contact_timeconst < 2 * self.dt - 1e-12:
            raise InvalidParameterError(
                f"contact_timeconst={self.contact_timeconst} s must be at least 2·dt={2 * self.dt} s (MuJoCo's limit)"
            )
        if self.stance_width < self.foot_width:
            raise InvalidParameterError("stance_width must be at least foot_width (the feet would overlap)")
        for plane in (0, 1):
            self.plant(plane)  # raises on K <= m g l
        if len(self.hand) != 3 or not np.all(np.isfinite(self.hand)):
            raise InvalidParameterError(f"hand={self.hand!r} must be three finite numbers")
        return self


def drc_hubo_balance(**overrides) -> BalanceModelSpec:
    """A DRC-Hubo-like model whose compliance reproduces the paper's fit (a, ω_n, ξ) = (38.33, 5.342, 0.07649).

    The body mass is the robot's 58.2 kg less two 5 kg feet and the 0.2 kg base; l, K and b come
    from :func:`reach_jax.balance.plant.from_identified` (l ≈ 1.0017 m). Both
    planes get the same compliance (the paper identifies one); override ``K``
    and ``b`` to differ.
    """
    m = overrides.pop("m", 48.0)
    p = from_identified(m=m)
    base = dict(m=m, l=float(p.l), K=(float(p.K),) * 2, b=(float(p.b),) * 2)
    base.update(overrides)
    return BalanceModelSpec(**base).validate()


def balance_mjcf(spec: BalanceModelSpec) -> str:
    """The MJCF text of the model described in the module docstring."""
    r = spec.sphere_radius
    corners = [
        (spec.foot_front, 0.5 * spec.foot_width),
        (spec.foot_front, -0.5 * spec.foot_width),
        (-spec.foot_back, 0.5 * spec.foot_width),
        (-spec.foot_back, -0.5 * spec.foot_width),
    ]

    def foot(name: str, y: float) -> str:
        geoms = "\n".join(
            f'        <geom name="{name}_c{i}" type="sphere" size="{r}" pos="{cx} {cy} {r}"/>\n'
            f'        <site name="{name}_s{i}" pos="{cx} {cy} 0" size="0.004"/>'
            for i, (cx, cy) in enumerate(corners)
        )
        return (
            f'      <body name="{name}" pos="0 {y} 0">\n'
            f'        <inertial pos="0 0 0.03" mass="{spec.foot_mass}" diaginertia="0.004 0.01 0.012"/>\n'
            f'        <site name="{name}_ft" pos="0 0 0" size="0.01"/>\n'
            f'        <geom name="{name}_sole" type="box" size="{0.5 * (spec.foot_front + spec.foot_back)} '
            f'{0.5 * spec.foot_width} 0.01" pos="{0.5 * (spec.foot_front - spec.foot_back)} 0 0.02" '
            f'contype="0" conaffinity="0" rgba="0.3 0.3 0.35 1"/>\n'
            f"{geoms}\n"
            f"      </body>"
        )

    hx, hy, hz = spec.hand
    I = spec.body_inertia
    return f"""<mujoco model="reach_jax_balance">
  <compiler angle="radian"/>
  <option timestep="{spec.dt}" gravity="0 0 {-spec.g}" iterations="{spec.iterations}"
          ls_iterations="{spec.ls_iterations}" cone="{spec.cone}" solver="Newton"/>
  <default>
    <geom friction="{spec.friction} 0.005 0.0001" condim="3"
          solref="{spec.contact_timeconst} {spec.contact_dampratio}"/>
  </default>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="3 3 0.1" rgba="0.8 0.8 0.8 1"/>
    <body name="base" pos="0 0 0">
      <freejoint name="root"/>
      <inertial pos="0 0 0.02" mass="{BASE_MASS}" diaginertia="0.001 0.001 0.001"/>
{foot("foot_r", -0.5 * spec.stance_width)}
{foot("foot_l", 0.5 * spec.stance_width)}
      <body name="body" pos="0 0 0">
        <joint name="pitch" type="hinge" axis="0 1 0" damping="{spec.b[0]}"/>
        <joint name="roll" type="hinge" axis="-1 0 0" damping="{spec.b[1]}"/>
        <inertial pos="0 0 {spec.l}" mass="{spec.m}" diaginertia="{I} {I} {I}"/>
        <geom name="torso" type="capsule" fromto="0 0 0.1 0 0 {spec.l}" size="0.04" mass="0"
              contype="0" conaffinity="0" rgba="0.2 0.4 0.8 1"/>
        <site name="com" pos="0 0 {spec.l}" size="0.02"/>
        <site name="hand" pos="{hx} {hy} {hz}" size="0.02"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="u_pitch" joint="pitch" kp="{spec.K[0]}" ctrllimited="false"/>
    <position name="u_roll" joint="roll" kp="{spec.K[1]}" ctrllimited="false"/>
  </actuator>
  <sensor>
    <force name="f_r" site="foot_r_ft"/>
    <torque name="t_r" site="foot_r_ft"/>
    <force name="f_l" site="foot_l_ft"/>
    <torque name="t_l" site="foot_l_ft"/>
  </sensor>
</mujoco>
"""


@dataclasses.dataclass(frozen=True, eq=False)
class BalanceSim:
    """A compiled balance model: the C MuJoCo model, its MJX twin and the indices the rollout reads.

    ``qpos0``/``qvel0`` are a settled rest state (contacts at equilibrium), the
    start of every rollout. Build with :func:`make_sim`.
    """

    spec: BalanceModelSpec
    mj_model: mujoco.MjModel
    mjx_model: object
    qpos0: np.ndarray
    qvel0: np.ndarray
    body_id: int
    hand_site: int
    ft_sites: tuple[int, int]
    ft_sensors: tuple[int, int, int, int]
    corner_sites: tuple[int, ...]
    corner_z0: np.ndarray

    @property
    def dt(self) -> float:
        return self.spec.dt


def _settle(m: mujoco.MjModel, seconds: float = 1.0) -> mujoco.MjData:
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    for _ in range(int(round(seconds / m.opt.timestep))):
        mujoco.mj_step(m, d)
    d.qvel[:] = 0.0
    mujoco.mj_forward(m, d)
    return d


@functools.lru_cache(maxsize=8)
def make_sim(spec: BalanceModelSpec | None = None) -> BalanceSim:
    """Compile ``spec`` (default :func:`drc_hubo_balance`) for C MuJoCo and MJX; settle it at rest.

    Cached per spec (specs are frozen and hashable), so repeated calls share one
    MJX model and its compiled rollouts.
    """
    spec = (spec or drc_hubo_balance()).validate()
    mjx = import_mjx()
    m = mujoco.MjModel.from_xml_string(balance_mjcf(spec))
    d = _settle(m)
    site = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, name)  # noqa: E731
    corners = tuple(site(f"{f}_s{i}") for f in ("foot_r", "foot_l") for i in range(4))
    return BalanceSim(
        spec=spec,
        mj_model=m,
        mjx_model=mjx.put_model(m),
        qpos0=d.qpos.copy(),
        qvel0=d.qvel.copy(),
        body_id=mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "body"),
        hand_site=site("hand"),
        ft_sites=(site("foot_r_ft"), site("foot_l_ft")),
        ft_sensors=tuple(
            int(m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, s)]) for s in ("f_r", "t_r", "f_l", "t_l")
        ),  # fmt: skip
        corner_sites=corners,
        corner_z0=d.site_xpos[list(corners), 2].copy(),
    )


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PlantScale:
    """Factors on the true plant's body mass m, ankle stiffness K and damping b (eq. 3.1), against the spec's.

    The controller keeps the nominal model it was designed on; the simulated plant is the scaled one
    (:func:`scaled_model`): a wrong plant. Leaves: ``mass`` (), ``stiffness`` (2,), ``damping`` (2,)
    (sagittal, lateral); a leading batch axis for one plant per lane.
    """

    mass: jax.Array
    stiffness: jax.Array
    damping: jax.Array

    @staticmethod
    def nominal(dtype=jnp.float32) -> PlantScale:
        return PlantScale(mass=jnp.ones((), dtype), stiffness=jnp.ones(2, dtype), damping=jnp.ones(2, dtype))

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return tuple(np.shape(self.mass))


def validate_plants(plants: PlantScale, batch: tuple[int, ...], dtype) -> PlantScale:
    """``plants`` cast to ``dtype`` after checking one plant per lane of ``batch`` (mass batch, stiffness and damping
    batch + (2,)) and finite, positive factors; raises :class:`~reach_jax.errors.ShapeError` or
    :class:`~reach_jax.errors.InvalidParameterError`."""
    want = {"mass": batch, "stiffness": (*batch, 2), "damping": (*batch, 2)}
    for name, shape in want.items():
        got = tuple(np.shape(getattr(plants, name)))
        if got != shape:
            raise ShapeError(f"plants.{name} has shape {got}, expected {shape}: one plant per lane of {batch}")
    plants = jax.tree.map(lambda x: jnp.asarray(np.asarray(x), dtype), plants)
    if not all(bool(jnp.all(jnp.isfinite(x) & (x > 0))) for x in jax.tree.leaves(plants)):
        raise InvalidParameterError("plant scales must be finite and positive")
    return plants


def scaled_model(sim: BalanceSim, mx, scale: PlantScale | None):
    """``mx`` (the MJX model of ``sim``) with the body's mass and inertia times ``scale.mass``, the ankle servos'
    gain K times ``scale.stiffness`` and the hinges' damping b times ``scale.damping``; ``mx`` itself where
    ``scale`` is None (the nominal plant). Pure; vmap over ``scale``.

    What MuJoCo derives from the masses when it compiles a model (the constraint solver's inverse weights,
    ``body_invweight0``) keeps the nominal values: the contacts' softness moves by the order of the mass
    change (the C MuJoCo check in ``tests/balance/test_robustness.py`` bounds what that changes).
    """
    if scale is None:
        return mx
    m = sim.mj_model
    hinge = [int(m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j)]) for j in ("pitch", "roll")]
    servo = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, a) for a in ("u_pitch", "u_roll")]
    b, dt = sim.body_id, mx.body_mass.dtype
    k = jnp.asarray(scale.stiffness, dt)
    gain = mx.actuator_gainprm.at[jnp.asarray(servo), 0].multiply(k)
    bias = mx.actuator_biasprm.at[jnp.asarray(servo), 1].multiply(k)  # a position servo: bias = (0, -kp, -kv)
    return mx.replace(
        body_mass=mx.body_mass.at[b].multiply(jnp.asarray(scale.mass, dt)),
        body_inertia=mx.body_inertia.at[b].multiply(jnp.asarray(scale.mass, dt)),
        actuator_gainprm=gain,
        actuator_biasprm=bias,
        dof_damping=mx.dof_damping.at[jnp.asarray(hinge)].multiply(jnp.asarray(scale.damping, dt)),
    )


def scaled_plants(spec: BalanceModelSpec, scale: PlantScale) -> tuple[PendulumParams, PendulumParams]:
    """The eq. 3.1 parameters of the scaled plant, sagittal and lateral. Pure (traced ``scale`` allowed)."""
    return tuple(
        PendulumParams(
            K=spec.K[i] * scale.stiffness[..., i],
            b=spec.b[i] * scale.damping[..., i],
            m=spec.m * scale.mass,
            l=jnp.asarray(spec.l),
            g=jnp.asarray(spec.g),
        )  # fmt: skip
        for i in (0, 1)
    )


def scaled_spec(spec: BalanceModelSpec, scale: PlantScale) -> BalanceModelSpec:
    """The spec of the scaled plant, for C MuJoCo (one unbatched ``scale``)."""
    s = jax.tree.map(lambda x: np.asarray(x, float), scale)
    k, b = (tuple(float(v) for v in np.multiply(base, f)) for base, f in ((spec.K, s.stiffness), (spec.b, s.damping)))
    return dataclasses.replace(spec, m=spec.m * float(s.mass), body_inertia=spec.body_inertia * float(s.mass), K=k, b=b)
