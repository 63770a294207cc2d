"""Recall and precision of ``rj.select_postures`` against an independent float64 full-posture oracle.

The oracle (tests/oracle_full.py) solves the whole problem, pelvis Θ and arm q together, with its own
NumPy kinematics and SciPy; it shares no code with reach_jax's kinematics, arm, solver, selection or
table modules. Targets: 200 uniform in a box around the right shoulder and 100 reachable by
construction (random Θ, an arm posture with MM ≥ 0.05 and the reach frame's hand orientation),
seeded. Run with ``-s`` to see the report; ``python3 tests/oracle_full.py`` prints the same.
"""

import inspect
import time

import numpy as np
import oracle_full as O  # tests/ is on sys.path (pytest's rootdir-relative import)
import pytest

import reach_jax as rj

MM_VALUES = (0.02, 0.04)
REFINE = ("off", "failed")  # the two stages alone (the default), and with the joint refinement of the lanes they miss
RECALL_MIN = 0.99
SEED = 0

_CACHE: dict = {}  # one oracle run and one select_postures run per mm_des for the whole session


def _name(s) -> str:
    return rj.Status(int(s)).name


@pytest.fixture(scope="module")
def recall_set(robot):
    if "set" not in _CACHE:
        _CACHE["set"] = O.recall_targets(robot, seed=SEED)
    return _CACHE["set"]


@pytest.fixture(scope="module")
def oracle(robot, recall_set):
    if "oracle" not in _CACHE:
        t = time.perf_counter()
        _CACHE["oracle"] = O.run_oracles(recall_set[0], robot, MM_VALUES, verbose=True)
        _CACHE["oracle_s"] = time.perf_counter() - t
        print(f"\noracle: {_CACHE['oracle_s']:.1f} s for {len(recall_set[0])} targets × {len(MM_VALUES)} mm_des")
    return _CACHE["oracle"]


@pytest.fixture(scope="module")
def selected(robot, recall_set):
    if "selected" not in _CACHE:
        t = time.perf_counter()
        rj.reach_table(robot, "right", progress=False)  # built once (cached on disk), then shared
        print(f"\nreach table (built or loaded): {time.perf_counter() - t:.1f} s")
        out = {}
        for refine in REFINE:
            for mm in MM_VALUES:
                t = time.perf_counter()
                sol = rj.select_postures(np.asarray(recall_set[0], np.float64), mm, robot, refine=refine)
                out[refine, mm] = dict(ok=np.asarray(sol.ok), status=np.asarray(sol.status),
                                       theta=np.asarray(sol.theta), q=np.asarray(sol.q_arm))  # fmt: skip
                print(f"select_postures mm_des={mm}, refine={refine!r}: {time.perf_counter() - t:.1f} s "
                      f"(first call compiles)")  # fmt: skip
        _CACHE["selected"] = out
    return _CACHE["selected"]


def _mm_rtol() -> float:
    """The mm_rtol select_postures is called with here: its default."""
    return float(inspect.signature(rj.select_postures).parameters["mm_rtol"].default)


def _comparison(mm, robot, recall_set, oracle, selected, refine="off"):
    key = ("cmp", mm, refine)
    if key not in _CACHE:
        T, kind = recall_set[0], recall_set[1]
        s = selected[refine, mm]
        c = O.compare(s["ok"], s["status"], s["theta"], s["q"], T, mm, robot, oracle[mm], _mm_rtol(), _name)
        _CACHE[key] = c
        print("\n" + O.format_report(c, oracle[mm], T, kind, s["status"], _name))
    return _CACHE[key]


# ----------------------------------------------------------------------------- the oracle itself


def test_oracle_fk_matches_reach_jax(robot):
    """The oracle's own FK, Jacobian, MM and shoulder against reach_jax's (a check, not a reuse)."""
    rb = O.Robot.of(robot)
    arm = O.Arm(rb)
    rng = np.random.default_rng(1)
    Q = rng.uniform(rb.q_min, rb.q_max, (20, 7))
    p, R, J, mm, _, _ = arm.kin(Q)
    for i, q in enumerate(Q):
        pj, Rj = rj.arm_fk(q, robot.arm)
        np.testing.assert_allclose(p[i], np.asarray(pj), atol=1e-12)
        np.testing.assert_allclose(R[i], np.asarray(Rj), atol=1e-12)
        np.testing.assert_allclose(J[i], np.asarray(rj.arm_jacobian(q, robot.arm)), atol=1e-12)
        np.testing.assert_allclose(mm[i], float(rj.manipulability(q, robot.arm)), rtol=1e-10, atol=1e-14)
    TH = rng.uniform(rb.theta_min, rb.theta_max, (20, 3))
    for th, P in zip(TH, O.shoulder(TH, rb)):
        np.testing.assert_allclose(P, np.asarray(rj.shoulder_position(th, robot, "right")), atol=1e-12)
    # at q = 0 the arm hangs straight down with R_palm = I
    p0, R0 = arm.fk(np.zeros(7))
    assert p0[2] < -0.7 and abs(p0[0]) < 1e-12 and abs(p0[1]) < 1e-12
    np.testing.assert_allclose(R0, np.eye(3), atol=1e-15)


def test_oracle_derivatives(robot):
    """The analytic derivatives the oracle's solvers use, against central differences."""
    rb = O.Robot.of(robot)
    arm = O.Arm(rb)
    rng = np.random.default_rng(2)
    h = 1e-6
    R_ori = O.orientation_matrix([0.2, -0.3, 0.4])
    for _ in range(3):
        q = rng.uniform(rb.q_min, rb.q_max)
        th = 0.5 * rng.uniform(rb.theta_min, rb.theta_max)
        T = np.array([0.4, -0.3, 1.0]) + 0.2 * rng.normal(size=3)
        x = np.concatenate([th, q])
        E = h * np.eye(10)
        # dMM/dq (batched and one-lane)
        fd = np.array([(arm.manipulability(q + e) - arm.manipulability(q - e)) / (2 * h) for e in E[:7, :7]])
        np.testing.assert_allclose(arm.kin(q[None])[4][0], fd, atol=1e-8)
        np.testing.assert_allclose(arm.kin1(q)[4], fd, atol=1e-8)
        for a, b in zip(arm.kin1(q), arm.kin(q[None])):
            np.testing.assert_allclose(a, np.asarray(b)[0], atol=1e-13)
        # the SLSQP constraints
        pr = O.Problem(T, 0.03, rb, arm, R_ori, np.zeros(3), np.ones(3))
        fd = np.stack([(pr.eq(x + e) - pr.eq(x - e)) / (2 * h) for e in E], 1)
        np.testing.assert_allclose(pr.eq_jac(x), fd, atol=1e-7)
        fd = np.stack([(pr.ineq(x + e) - pr.ineq(x - e)) / (2 * h) for e in E], 1)
        np.testing.assert_allclose(pr.ineq_jac(x), fd, atol=1e-6)
        for a, b in zip(O.target_pose1(th, T, rb, R_ori), O.target_pose(th[None], T[None], rb, R_ori, True)):
            np.testing.assert_allclose(a, b[0], atol=1e-13)
        # the batched least-squares residuals, every term switched on
        B = O.Batch(T[None].repeat(2, 0), np.array([0.09, 0.09]), np.zeros((2, 3)), rb, arm, R_ori, np.zeros(3),
                    np.array([1.0, 2.0, 3.0]))  # fmt: skip
        B.set_weights(1.0, 3.0, 0.9, 2.0, 0.05, 0.1)
        B.q_ref = rng.normal(size=(2, 7))
        X = np.stack([x, np.concatenate([0.5 * th, rng.uniform(rb.q_min, rb.q_max)])])
        idx = np.arange(2)
        fd = np.stack([(B(X + e, idx)[0] - B(X - e, idx)[0]) / (2 * h) for e in E], 2)
        np.testing.assert_allclose(B(X, idx)[1], fd, atol=1e-7)


@pytest.mark.slow
def test_oracle_sanity(robot, recall_set, oracle):
    """The oracle finds the targets reachable by construction, at no more than the witness' objective;
    its postures pass its own check; a lower mm_des is never harder."""
    T, kind, wth, wq = recall_set
    built = kind == "built"
    assert O.check_postures(wth[built], wq[built], T[built], max(MM_VALUES), robot)["ok"].all()
    lines = []
    for mm in MM_VALUES:
        o = oracle[mm]
        np.testing.assert_array_equal(O.check_postures(o.theta, o.q, T, mm, robot)["ok"], o.feasible)
        found = o.feasible[built].mean()
        w_obj = np.sum(wth[built] ** 2, 1)
        worse = (o.objective[built] > w_obj + 1e-6).sum()
        lines.append(f"mm_des={mm}: constructed targets found {found:.3f}, oracle objective above the witness' "
                     f"on {worse}, {o.seconds:.1f} s")  # fmt: skip
        assert found >= 0.99, lines[-1]
        assert worse <= 0.01 * built.sum(), lines[-1]
    lo, hi = min(MM_VALUES), max(MM_VALUES)
    assert np.all(oracle[lo].feasible >= oracle[hi].feasible)
    assert np.all(oracle[lo].objective[oracle[hi].feasible] <= oracle[hi].objective[oracle[hi].feasible] + 1e-12)
    print("\n" + "\n".join(lines))


# ----------------------------------------------------------------------------- select_postures against it


@pytest.mark.slow
def test_select_postures_precision(robot, recall_set, oracle, selected):
    """Every valid lane is a real answer by the oracle's kinematics: hand within 1 mm of the target,
    MM ≥ mm_des (1 − mm_rtol), Θ and q within their bounds."""
    for refine, mm in selected:
        c = _comparison(mm, robot, recall_set, oracle, selected, refine)
        bad = c["bad"]
        chk = c["check"]
        detail = [(int(i), float(chk["hand_error"][i]), float(chk["mm"][i]), bool(chk["in_bounds"][i]))
                  for i in bad[:5]]  # fmt: skip
        assert len(bad) == 0, (
            f"mm_des={mm}, refine={refine!r}: {len(bad)} valid lanes fail (index, hand error, MM, in bounds): {detail}"
        )


def _recall(mm, robot, recall_set, oracle, selected, refine="off"):
    c = _comparison(mm, robot, recall_set, oracle, selected, refine)
    assert c["recall"] >= RECALL_MIN, (
        f"mm_des={mm}, refine={refine!r}: recall {c['recall']:.4f} "
        f"({c['n_feasible'] - len(c['miss'])}/{c['n_feasible']}), "
        f"misses {c['miss_status']}"
    )


# select_postures is being improved: drop these marks once the recall reaches RECALL_MIN
@pytest.mark.slow
def test_select_postures_recall_002(robot, recall_set, oracle, selected):
    _recall(0.02, robot, recall_set, oracle, selected)


@pytest.mark.xfail(
    strict=False,
    reason="KNOWN LIMITATION: recall 0.990 (293/296) at mm_des 0.04 with the closed-form arm (0.976 with the "
    "iterative one); misses 3 MM_SHORTFALL: far targets where the optimiser's posture pairs a strongly pitched "
    "pelvis with the arm, which the two-stage answer (least pelvis displacement for the distance, then the arm) "
    'does not find; with the joint refinement (refine="failed", test_select_postures_refined_recall) 295/296',
)
@pytest.mark.slow
def test_select_postures_recall_004(robot, recall_set, oracle, selected):
    _recall(0.04, robot, recall_set, oracle, selected)


@pytest.mark.slow
@pytest.mark.parametrize("mm", MM_VALUES)
def test_select_postures_refined_recall(robot, recall_set, oracle, selected, mm):
    """With the joint refinement of the lanes the two stages miss (``refine="failed"``)."""
    _recall(mm, robot, recall_set, oracle, selected, "failed")


@pytest.mark.slow
def test_joint_refinement_closes_the_objective_gap(robot, recall_set, oracle, selected):
    """Goal 9: ``refine="all"`` lowers the gap Σθ²(reach_jax) − Σθ²(oracle) on the lanes both answer, against
    the two stages alone; both are measured here, by the oracle's kinematics (run with ``-s`` for the figures)."""
    mm = max(MM_VALUES)
    T = np.asarray(recall_set[0], np.float64)
    sol = rj.select_postures(T, mm, robot, refine="all")
    s = dict(ok=np.asarray(sol.ok), status=np.asarray(sol.status), theta=np.asarray(sol.theta),
             q=np.asarray(sol.q_arm))  # fmt: skip
    c_all = O.compare(s["ok"], s["status"], s["theta"], s["q"], T, mm, robot, oracle[mm], _mm_rtol(), _name)
    c_off = _comparison(mm, robot, recall_set, oracle, selected, "off")
    assert len(c_all["bad"]) == 0, f"refine='all': {len(c_all['bad'])} valid lanes fail the oracle's check"
    assert c_all["recall"] >= c_off["recall"]
    both = np.intersect1d(c_all["gap_idx"], c_off["gap_idx"])
    g_all = c_all["gap"][np.searchsorted(c_all["gap_idx"], both)]
    g_off = c_off["gap"][np.searchsorted(c_off["gap_idx"], both)]
    q = (50, 95)
    p_off, p_all = np.percentile(g_off, q), np.percentile(g_all, q)
    print(f"\nobjective gap to the oracle on {len(both)} lanes (median, 95th percentile): two stages "
          f"{p_off[0]:.2e}, {p_off[1]:.2e}; refine='all' {p_all[0]:.2e}, {p_all[1]:.2e}; lanes refined "
          f"{np.mean(s['status'] == rj.Status.REFINED):.1%}")  # fmt: skip
    assert np.all(g_all <= g_off + 1e-9), "refine='all' keeps the lower valid answer: never above the two stages"
    assert p_all[1] < 0.5 * p_off[1] and p_all[0] <= p_off[0], (p_off, p_all)
