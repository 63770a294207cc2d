"""Disturbance scenarios as batched data (paper §3.3, §4): push, collision, lift, release.

A :class:`Scenario` is a pytree of arrays; the force at the hand at time t is
a closed-form function of it (:func:`hand_force`), so a batch of scenarios is a
stacked pytree and the rollout vmaps over it. Every scenario may combine all
parts; a part with zero force or mass is inactive.

- **push**: force ``push_force`` (N, world) during [push_t0, push_t0 + push_duration).
- **collision**: sustained force ``contact_force`` during [contact_t0, contact_t1).
- **lift**: a payload of ``payload_mass`` kg at the hand, its weight ramped in
  linearly over ``lift_duration`` from ``lift_t0`` (the hand taking the load).
- **release**: the payload removed at once at ``release_t``.
- **noise**: Gaussian ZMP sensor noise of ``noise_std`` metres, from ``key``.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from reach_jax.balance.plant import GRAVITY
from reach_jax.errors import InvalidParameterError, UnknownNameError

NEVER = 1e9
"""A time (s) that is never reached: the default start of inactive parts."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Scenario:
    """One disturbance scenario (leaves are scalars or (3,) forces; stack for a batch). Units: N, s, kg, m."""

    push_force: jax.Array
    push_t0: jax.Array
    push_duration: jax.Array
    contact_force: jax.Array
    contact_t0: jax.Array
    contact_t1: jax.Array
    payload_mass: jax.Array
    lift_t0: jax.Array
    lift_duration: jax.Array
    release_t: jax.Array
    noise_std: jax.Array
    key: jax.Array

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return tuple(np.shape(self.push_t0))

    def last_event(self) -> jax.Array:
        """Time (s) of the last change of the hand force: where settling is measured from."""
        ev = jnp.stack(
            [
                jnp.where(jnp.any(self.push_force != 0, -1), self.push_t0 + self.push_duration, 0.0),
                jnp.where(jnp.any(self.contact_force != 0, -1), jnp.minimum(self.contact_t1, NEVER), 0.0),
                jnp.where(self.payload_mass > 0, self.lift_t0 + self.lift_duration, 0.0),
                jnp.where((self.payload_mass > 0) & (self.release_t < NEVER), self.release_t, 0.0),
            ]
        )
        ev = jnp.where(ev >= NEVER, 0.0, ev)
        return jnp.max(ev, axis=0)


def scenario(
    push_force=(0.0, 0.0, 0.0),
    push_t0=NEVER,
    push_duration=0.1,
    contact_force=(0.0, 0.0, 0.0),
    contact_t0=NEVER,
    contact_t1=NEVER,
    payload_mass=0.0,
    lift_t0=NEVER,
    lift_duration=0.5,
    release_t=NEVER,
    noise_std=0.0,
    seed=0,
) -> Scenario:
    """Build one scenario, validating eagerly (raises :class:`InvalidParameterError`)."""
    vals = dict(
        push_t0=push_t0,
        push_duration=push_duration,
        contact_t0=contact_t0,
        contact_t1=contact_t1,
        payload_mass=payload_mass,
        lift_t0=lift_t0,
        lift_duration=lift_duration,
        release_t=release_t,
        noise_std=noise_std,
    )
    for name, v in vals.items():
        if not np.isfinite(v):
            raise InvalidParameterError(f"scenario {name}={v!r} must be finite")
    for name in ("push_duration", "lift_duration", "payload_mass", "noise_std"):
        if vals[name] < 0:
            raise InvalidParameterError(f"scenario {name}={vals[name]!r} must be non-negative")
    if contact_t1 < contact_t0:
        raise InvalidParameterError("scenario contact_t1 must not precede contact_t0")
    if payload_mass > 0 and release_t < NEVER and release_t < lift_t0:
        raise InvalidParameterError("scenario release_t must not precede lift_t0")
    forces = {}
    for name, v in (("push_force", push_force), ("contact_force", contact_force)):
        a = np.asarray(v, dtype=float)
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise InvalidParameterError(f"scenario {name}={v!r} must be three finite numbers (N)")
        forces[name] = jnp.asarray(a)
    f = lambda v: jnp.asarray(float(v))  # noqa: E731
    return Scenario(
        **forces,
        **{k: f(v) for k, v in vals.items()},
        key=jax.random.key_data(jax.random.key(seed)),
    )


def preset(name: str, mass: float = 5.0, force: float = 60.0, t0: float | None = None) -> Scenario:
    """A named scenario: ``push``, ``collision``, ``lift``, ``release``, ``lift-release`` or ``fig15``
    (:func:`fig15`: a grasp force of ``force`` / 6, 10 N at the default; ``t0`` ignored).

    ``mass`` (kg) is the payload of lift/release, ``force`` (N) the magnitude of
    push/collision (applied forward, +x, at the hand), ``t0`` (s) the onset of
    the named event (default 0.3 s; for ``release`` 2.0 s, after the payload
    was taken over 0.5 s from t = 0 and the robot settled with it).
    """
    if t0 is None:
        t0 = 2.0 if name == "release" else 0.3
    if name == "push":
        return scenario(push_force=(force, 0, 0), push_t0=t0, push_duration=0.1)
    if name == "collision":
        return scenario(contact_force=(-force / 3, 0, 0), contact_t0=t0, contact_t1=t0 + 1.5)
    if name == "lift":
        return scenario(payload_mass=mass, lift_t0=t0, lift_duration=0.5)
    if name == "release":
        return scenario(payload_mass=mass, lift_t0=0.0, lift_duration=0.5, release_t=t0)
    if name == "lift-release":
        return scenario(payload_mass=mass, lift_t0=t0, lift_duration=0.5, release_t=t0 + 2.0)
    if name == "fig15":
        return fig15(mass=mass, grasp_force=force / 6)
    raise UnknownNameError(f"unknown scenario {name!r}: expected one of {PRESETS}")


PRESETS = ("push", "collision", "lift", "release", "lift-release", "fig15")

FIG15_EVENTS = (("grasp", 12.0), ("lift", 20.0), ("lifted", 27.0), ("release", 37.0))
"""The events of the paper's Fig. 15 experiment (§4.2), name and time (s): the hand reaches the debris and grasps
it at 12 s, takes its weight from 20 s (an assumed start: the paper gives the end only), has lifted it completely
at 27 s, and releases it at 37 s."""

FIG15_DURATION = 45.0
"""Length (s) of the Fig. 15 timeline: 8 s after the release."""


def fig15(mass: float = 3.0, grasp_force: float = 10.0) -> Scenario:
    """The paper's Fig. 15 timeline (:data:`FIG15_EVENTS`) as one scenario.

    From the grasp until the lift starts, the grasp presses on the hand with ``grasp_force`` N backward (−x:
    the paper's "unknown external forces ... because of the grasping power"); the debris' weight, ``mass``
    kg, is taken in linearly until it is lifted completely, carried, and released at once.
    """
    (_, t_grasp), (_, t_lift), (_, t_lifted), (_, t_release) = FIG15_EVENTS
    return scenario(contact_force=(-grasp_force, 0.0, 0.0), contact_t0=t_grasp, contact_t1=t_lift,
                    payload_mass=mass, lift_t0=t_lift, lift_duration=t_lifted - t_lift,
                    release_t=t_release)  # fmt: skip


def stack(scenarios) -> Scenario:
    """Stack single scenarios into one batched :class:`Scenario` (leading axis = batch)."""
    scenarios = list(scenarios)
    if not scenarios:
        raise InvalidParameterError("stack needs at least one scenario")
    return jax.tree.map(lambda *xs: jnp.stack(xs), *scenarios)


def random_scenarios(
    key, n: int, duration: float, max_mass: float = 5.0, max_push: float = 50.0, noise_std: float = 0.0
) -> Scenario:
    """``n`` random combinations of push, collision, lift and release inside [0, duration] s.

    Each part is present with probability 1/2 (at least the lift or the push
    always is); payloads uniform in [1, max_mass] kg, pushes in any horizontal
    direction up to ``max_push`` N for 0.1 s.
    """
    if n < 1 or duration <= 0:
        raise InvalidParameterError("random_scenarios needs n ≥ 1 and duration > 0")
    ks = jax.random.split(key, 10)
    u = lambda k, lo, hi: jax.random.uniform(k, (n,), minval=lo, maxval=hi)  # noqa: E731
    on = jax.random.bernoulli(ks[0], 0.5, (4, n))
    on = on.at[0].set(on[0] | ~on[2])  # a push whenever there is no lift
    ang = u(ks[1], -np.pi, np.pi)
    push_mag = u(ks[2], 0.3 * max_push, max_push)
    push_force = jnp.where(on[0][:, None], jnp.stack([jnp.cos(ang), jnp.sin(ang), 0 * ang], -1) * push_mag[:, None], 0)
    push_t0 = u(ks[3], 0.05 * duration, 0.4 * duration)
    contact_force = jnp.where(on[1][:, None], jnp.stack([u(ks[4], -30, 30), u(ks[5], -15, 15), 0 * ang], -1), 0)
    contact_t0 = u(ks[6], 0.1 * duration, 0.5 * duration)
    mass = jnp.where(on[2], u(ks[7], 1.0, max_mass), 0.0)
    lift_t0 = u(ks[8], 0.05 * duration, 0.3 * duration)
    release_t = jnp.where(on[3], lift_t0 + 0.5 + u(ks[9], 0.1, 0.3) * duration, NEVER)
    keys = jax.vmap(lambda k: jax.random.key_data(k))(jax.random.split(ks[9], n))
    return Scenario(
        push_force=push_force,
        push_t0=push_t0,
        push_duration=jnp.full((n,), 0.1),
        contact_force=contact_force,
        contact_t0=contact_t0,
        contact_t1=contact_t0 + 0.3 * duration,
        payload_mass=mass,
        lift_t0=lift_t0,
        lift_duration=jnp.full((n,), 0.4),
        release_t=release_t,
        noise_std=jnp.full((n,), float(noise_std)),
        key=keys,
    )


def hand_force(s: Scenario, t: jax.Array, g: float = GRAVITY) -> jax.Array:
    """World force (3,) in newtons acting at the hand at time t (s) for one scenario."""
    push = jnp.where((t >= s.push_t0) & (t < s.push_t0 + s.push_duration), 1.0, 0.0) * s.push_force
    contact = jnp.where((t >= s.contact_t0) & (t < s.contact_t1), 1.0, 0.0) * s.contact_force
    ramp = jnp.clip((t - s.lift_t0) / jnp.maximum(s.lift_duration, 1e-9), 0.0, 1.0)
    ramp = jnp.where(t >= s.lift_t0, ramp, 0.0)
    held = jnp.where(t < s.release_t, ramp, 0.0)
    payload = jnp.stack([0.0 * t, 0.0 * t, -s.payload_mass * g * held])
    return push + contact + payload
