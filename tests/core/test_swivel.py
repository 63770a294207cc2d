"""The closed-form S-R-S arm IK (reach_jax.swivel), layer by layer.

Oracles: the generic forward kinematics and Jacobian of reach_jax.kinematics (a serial product of joint
rotations, no closed form) and NumPy's determinant; the search against known feasible postures (random
joint angles within the limits) and against a dense sample of the self-motion.
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from reach_jax import swivel
from reach_jax.arm import ArmIKOptions, resolve_method
from reach_jax.kinematics import arm_fk, arm_jacobian


@pytest.fixture(scope="module")
def arm(robot):
    return robot.arm


def _random_q(arm, n, seed=0):
    rng = np.random.default_rng(seed)
    return jnp.asarray(rng.uniform(np.asarray(arm.q_min), np.asarray(arm.q_max), size=(n, 7)))


def _rot_err(R, R_t):
    return np.linalg.norm(0.5 * np.sum(np.cross(np.swapaxes(R, -1, -2), np.swapaxes(R_t, -1, -2)), axis=-2), axis=-1)


def test_structure(robot, arm):
    assert swivel.is_srs(arm) and swivel.is_srs(arm.mirrored())
    bent = dataclasses.replace(arm, offsets=arm.offsets.at[5].set(jnp.array([0.0, 0.0, -0.02])))  # wrist offset
    assert not swivel.is_srs(bent)
    skew = dataclasses.replace(arm, axes=arm.axes.at[1].set(jnp.array([1.0, 0.3, 0.0])))  # shoulder not orthogonal
    assert not swivel.is_srs(skew)
    assert resolve_method(ArmIKOptions(), arm).method == "swivel"
    assert resolve_method(ArmIKOptions(), bent).method == "dls"
    assert resolve_method(ArmIKOptions(method="dls"), arm).method == "dls"
    traced = jax.jit(lambda a: jnp.asarray(resolve_method(ArmIKOptions(), a).method == "auto"))(arm)
    assert bool(traced)  # undecided while tracing a robot argument


def test_every_branch_reaches_the_pose(arm):
    """All 8 closed-form postures (2 elbows × 2 shoulder × 2 wrist branches) at any swivel angle put the palm
    on the pose, by the generic FK; and each elbow angle gives the wrist distance asked for."""
    Q = _random_q(arm, 200)
    P, R = jax.vmap(lambda q: arm_fk(q, arm))(Q)
    psi = jnp.linspace(-3.0, 3.0, 200)
    w = P - jnp.einsum("nij,j->ni", R, arm.offsets[7])
    q4, ok = jax.vmap(lambda w: swivel.elbow_angles(jnp.dot(w, w), arm))(w)
    assert bool(jnp.all(ok))
    qs = jax.vmap(lambda p, r, s, e: jax.vmap(lambda k: swivel.swivel_postures(p, r, s, k, arm))(e))(P, R, psi, q4)
    Pq, Rq = jax.vmap(jax.vmap(jax.vmap(lambda q: arm_fk(q, arm))))(qs)  # (200, 2, 4, ...)
    assert float(jnp.max(jnp.abs(Pq - P[:, None, None]))) < 1e-9
    assert float(np.max(_rot_err(np.asarray(Rq), np.asarray(R)[:, None, None]))) < 1e-9
    # the one of them that the random posture is: its own elbow angle is one of the two roots
    d = np.min(np.abs(np.angle(np.exp(1j * (np.asarray(q4) - np.asarray(Q)[:, 3:4])))), axis=1)
    assert float(d.max()) < 1e-6


def test_unreachable_distance(arm):
    q4, ok = swivel.elbow_angles(jnp.asarray(0.9**2), arm)  # beyond the straight arm (0.741 m)
    assert not bool(ok) and bool(jnp.all(jnp.isfinite(q4)))
    q, reached, mm, err = swivel.swivel_ik(jnp.array([0.0, 0.0, -0.9]), jnp.eye(3), arm)
    assert not bool(reached) and float(mm) == 0.0 and float(jnp.linalg.norm(err[:3])) > 0.1


def _mm_numpy(q, arm):
    J = np.asarray(arm_jacobian(jnp.asarray(q), arm))
    return np.sqrt(max(np.linalg.det(J @ J.T), 0.0))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=7, max_size=7))
def test_closed_form_manipulability(arm, q):
    """√det(JJᵀ) by Cauchy–Binet at the wrist centre equals NumPy's determinant of the generic Jacobian."""
    q = np.asarray(q)
    assert float(swivel.srs_manipulability(jnp.asarray(q), arm)) == pytest.approx(
        _mm_numpy(q, arm), rel=1e-9, abs=1e-12
    )


def _dense_best(p, R, arm, n=720):
    """Best MM within the limits over a dense sample of the self-motion (both elbows, every branch)."""
    w = p - R @ arm.offsets[7]
    q4, ok = swivel.elbow_angles(jnp.dot(w, w), arm)
    psi = jnp.linspace(0.0, 2 * np.pi, n, endpoint=False)
    qs = jax.vmap(lambda e: jax.vmap(lambda s: swivel.swivel_postures(p, R, s, e, arm))(psi))(q4).reshape(-1, 7)
    inside = jnp.all((qs >= arm.q_min) & (qs <= arm.q_max), axis=1)
    mm = jax.vmap(lambda q: jnp.sqrt(jnp.maximum(jnp.linalg.det(arm_jacobian(q, arm) @ arm_jacobian(q, arm).T), 0)))(qs)
    return jnp.max(jnp.where(inside & ok, mm, 0.0))


def test_search_finds_the_best_posture(arm):
    """On 300 poses of random feasible postures: always reached within the limits; MM at least that of the
    posture that made the pose on ≥ 99 % of them (the exception seen: a generating posture at the wrist's
    singularity, cos q₆ ≈ 0, where the self-motion branches), and within 1 % of a dense 720-sample search
    on ≥ 97 % (measured 98.3 %: a feasible window narrower than the 24 samples' spacing is missed)."""
    Q = _random_q(arm, 300, seed=1)
    P, R = jax.vmap(lambda q: arm_fk(q, arm))(Q)
    q, reached, mm, err = jax.jit(jax.vmap(lambda p, r: swivel.swivel_ik(p, r, arm)))(P, R)
    assert bool(jnp.all(reached))
    assert bool(jnp.all((q >= arm.q_min) & (q <= arm.q_max)))
    assert float(jnp.max(jnp.abs(err))) < 1e-9
    mm0 = np.array([_mm_numpy(x, arm) for x in np.asarray(Q)])
    mm_q = np.array([_mm_numpy(x, arm) for x in np.asarray(q)])
    np.testing.assert_allclose(np.asarray(mm), mm_q, rtol=1e-9, atol=1e-12)  # the MM reported is q's
    assert float(np.mean(np.asarray(mm) >= mm0 * (1 - 1e-3))) >= 0.99
    dense = np.asarray(jax.jit(jax.vmap(lambda p, r: _dense_best(p, r, arm)))(P, R))
    ratio = np.asarray(mm) / dense
    assert float(np.mean(ratio >= 0.99)) >= 0.97, np.sort(ratio)[:10]


def test_vmap_equals_loop_and_bad_lanes(arm):
    Q = _random_q(arm, 6, seed=2)
    P, R = jax.vmap(lambda q: arm_fk(q, arm))(Q)
    P = P.at[2].set(jnp.nan)  # one bad lane
    batched = jax.vmap(lambda p, r: swivel.swivel_ik(p, r, arm))(P, R)
    for i in range(6):
        one = swivel.swivel_ik(P[i], R[i], arm)
        for a, b in zip(batched, one):
            np.testing.assert_allclose(np.asarray(a[i]), np.asarray(b), rtol=1e-12, atol=1e-12)
    assert not bool(batched[1][2])
    others = np.asarray(batched[1])[[0, 1, 3, 4, 5]]
    assert others.all()


def test_vector_grid_equals_the_loop(arm):
    """The grid's vectorised evaluation (the accelerators' default) against the loop, lane for lane: feasible
    poses, poses off the limits (the least-violation fallback), out of reach, NaN. Reached lanes: the same
    posture, MM and error. Unreached lanes: the same violation, not always the same angles. Where an elbow outside
    its limits sets the margin whatever ψ, the samples tie, and the two compiled evaluations round differently."""
    Q = _random_q(arm, 120, seed=4)
    P, R = jax.vmap(lambda q: arm_fk(q, arm))(Q)
    rng = np.random.default_rng(4)
    R = R.at[:30].set(jnp.asarray(Rotation.random(30, random_state=rng).as_matrix()))  # often off the limits
    P = P.at[30:40].multiply(3.0).at[40].set(jnp.nan)  # out of reach, and a bad lane
    out = {}
    for grid in ("loop", "vector"):
        o = swivel.SwivelOptions(grid=grid)
        out[grid] = jax.jit(jax.vmap(lambda p, r, o=o: swivel.swivel_ik(p, r, arm, o)))(P, R)
    reached = np.asarray(out["loop"][1])
    assert 0 < reached[:30].sum() < 30 and not reached[30:41].any()  # every kind of lane is there
    np.testing.assert_array_equal(np.asarray(out["vector"][1]), reached)
    for a, b in zip(out["loop"], out["vector"]):  # the answers
        np.testing.assert_allclose(np.asarray(b)[reached], np.asarray(a)[reached], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(np.asarray(out["vector"][2]), np.asarray(out["loop"][2]))  # MM 0 where none

    def violation(q):  # the fallback: the least limit violation, where a margin independent of ψ ties many samples
        q = np.asarray(q)
        return np.min(np.minimum(q - np.asarray(arm.q_min), np.asarray(arm.q_max) - q), axis=1)

    np.testing.assert_allclose(violation(out["vector"][0]), violation(out["loop"][0]), rtol=0, atol=1e-12)


def test_float32(arm):
    arm32 = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), arm)
    Q = _random_q(arm, 50, seed=3).astype(jnp.float32)
    P, R = jax.vmap(lambda q: arm_fk(q, arm32))(Q)
    q, reached, mm, err = jax.vmap(lambda p, r: swivel.swivel_ik(p, r, arm32))(P, R)
    assert q.dtype == jnp.float32 and float(jnp.mean(reached)) == 1.0
    assert float(jnp.max(jnp.abs(err[:, :3]))) < 1e-5


def test_options_validate():
    from reach_jax.errors import InvalidParameterError, UnknownNameError

    with pytest.raises(InvalidParameterError):
        swivel.SwivelOptions(n_swivel=1)
    with pytest.raises(UnknownNameError):
        ArmIKOptions(method="closed")
    with pytest.raises(UnknownNameError, match="grid"):
        swivel.SwivelOptions(grid="batched")
    with pytest.raises(UnknownNameError, match="swivel_grid"):
        ArmIKOptions(swivel_grid="batched")


def test_swivel_refused_on_another_arm(arm):
    from reach_jax.errors import InvalidParameterError

    bent = dataclasses.replace(arm, offsets=arm.offsets.at[5].set(jnp.array([0.0, 0.0, -0.02])))
    with pytest.raises(InvalidParameterError, match="S-R-S"):
        resolve_method(ArmIKOptions(method="swivel"), bent)


def _recomposes(arm, triple, q):
    """Both branches of the decomposition of Rot(a₁, q₁) Rot(a₂, q₂) Rot(a₃, q₃) about a spherical triple's axes
    compose back to it (by the generic Rodrigues of reach_jax.kinematics)."""
    from reach_jax.kinematics import axis_angle

    axes = [arm.axes[i] for i in triple]

    def compose(angles):
        return functools.reduce(jnp.matmul, [axis_angle(a, jnp.asarray(x)) for a, x in zip(axes, angles)])

    R = compose(q)
    for b in np.asarray(swivel.euler_branches(R, *axes)):
        np.testing.assert_allclose(np.asarray(compose(b)), np.asarray(R), atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-3.1, 3.1), min_size=3, max_size=3), st.sampled_from([(0, 1, 2), (4, 5, 6)]))
def test_euler_branches_recompose(arm, q, triple):
    _recomposes(arm, triple, q)


@pytest.mark.parametrize("triple", [(0, 1, 2), (4, 5, 6)])
@pytest.mark.parametrize("middle", [np.pi / 2, -np.pi / 2])
def test_euler_at_the_singularity(arm, triple, middle):
    """At cos q₂ = 0 only q₁ ± q₃ is determined: the decomposition still composes back to the rotation."""
    _recomposes(arm, triple, (0.3, middle, 0.5))
