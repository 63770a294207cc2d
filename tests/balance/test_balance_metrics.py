"""Balance outcomes from synthetic traces (no MJX): a NaN or a lost ground contact fails every check.

The rollout of a diverged simulation logs NaN for the state, but the sensor ZMP reads 0 there (the normal force is
NaN, so below MIN_NORMAL_FORCE): the metrics must look at the whole trace, never read the ZMP alone as good.
"""

import dataclasses
import json
import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from reach_jax._util import cache
from reach_jax.balance import metrics, scenario
from reach_jax.balance import tune as T
from reach_jax.balance.model import BalanceModelSpec
from reach_jax.balance.rollout import canonical_scenarios
from reach_jax.balance.trace import Trace
from reach_jax.balance.zmp import polygon_margin, rectangle
from reach_jax.humanoid import removal
from reach_jax.humanoid import sim as hsim

SPEC = BalanceModelSpec()
T_TICKS = 500  # 2 s at 4 ms
PUSH = canonical_scenarios(scenario.preset("push"), jnp.float64)  # last event at 0.4 s


def _trace(zmp_x=None, **over) -> Trace:
    """A calm trace: a ZMP bump that decays by 1 s, feet down, 470 N on the soles."""
    t = np.arange(T_TICKS) * 0.004
    x = 0.03 * np.exp(-5 * np.clip(t - 0.3, 0, None)) * (t >= 0.3) if zmp_x is None else zmp_x
    tr = dict(
        t=t,
        zmp=np.stack([x, 0 * t], -1),
        u=np.zeros((T_TICKS, 2)),
        fz=np.full(T_TICKS, 470.0),
        foot_lift=np.full(T_TICKS, 1e-5),
        slip=np.full(T_TICKS, 1e-5),
        force=np.zeros((T_TICKS, 3)),
    )
    tr.update(over)
    if "margin" not in tr:  # the rectangle's margin in closed form: the nearest of its four edges
        x0, x1, y0, y1 = SPEC.support_polygon()
        x, y = tr["zmp"][..., 0], tr["zmp"][..., 1]
        tr["margin"] = np.minimum(np.minimum(x - x0, x1 - x), np.minimum(y - y0, y1 - y))
    return Trace(**{k: jnp.asarray(v, jnp.float64) for k, v in tr.items()})


def _blown_up() -> Trace:
    """What the 1 MN push produced: after the push, NaN state and normal force, a ZMP of exactly 0."""
    good = _trace()
    k = 80
    nan = lambda a: a.at[k:].set(jnp.nan)  # noqa: E731
    return dataclasses.replace(good, zmp=good.zmp.at[k:].set(0.0), fz=nan(good.fz), u=nan(good.u),
                               foot_lift=nan(good.foot_lift), slip=nan(good.slip))  # fmt: skip


@settings(max_examples=60, deadline=None)
@given(
    x=st.floats(-0.5, 0.5), y=st.floats(-0.5, 0.5), x0=st.floats(-0.3, -0.01), w=st.floats(0.02, 0.4),
    y0=st.floats(-0.3, -0.01), h=st.floats(0.02, 0.4),
)  # fmt: skip
def test_polygon_margin_of_a_rectangle_is_the_nearest_edge(x, y, x0, w, y0, h):
    """The margin the traces log and the metrics read: for a rectangle, min(x − x0, x1 − x, y − y0, y1 − y)
    inside and out (the pendulum's soles); by a rotation of the rectangle it must not change."""
    x1, y1 = x0 + w, y0 + h
    want = min(x - x0, x1 - x, y - y0, y1 - y)
    assert float(polygon_margin(np.array([x, y]), rectangle(x0, x1, y0, y1))) == pytest.approx(want, abs=1e-12)
    c, s_ = np.cos(0.7), np.sin(0.7)
    R = np.array([[c, -s_], [s_, c]])
    turned = float(polygon_margin(R @ np.array([x, y]), rectangle(x0, x1, y0, y1) @ R.T))
    assert turned == pytest.approx(want, abs=1e-12)


def test_a_calm_trace_passes():
    o = metrics.outcome(_trace(), PUSH, SPEC)
    assert not bool(o.diverged)
    assert bool(o.settled) and bool(o.inside_support)
    assert not bool(o.foot_lifted) and not bool(o.slipped)
    assert float(o.peak_zmp) == pytest.approx(0.03, rel=0.05)


@pytest.mark.parametrize("where", ["zmp", "fz", "foot_lift", "slip", "u", "force", "blown_up"])
def test_nan_anywhere_is_diverged_and_fails_every_check(where):
    if where == "blown_up":
        tr = _blown_up()
    else:
        tr = _trace()
        tr = dataclasses.replace(tr, **{where: getattr(tr, where).at[300].set(jnp.nan)})
    o = metrics.outcome(tr, PUSH, SPEC)
    assert bool(o.diverged)
    assert not bool(o.settled) and not bool(o.inside_support)
    assert bool(o.foot_lifted) and bool(o.slipped)
    for f in ("peak_zmp", "rms_zmp", "final_zmp", "settling_time", "min_margin", "max_foot_lift", "max_slip"):
        assert np.isnan(float(getattr(o, f))), f
    d = metrics.as_dict(o)
    json.dumps(d, allow_nan=False)  # strict JSON: None, not NaN
    assert d["diverged"] is True and d["settled"] is False and d["inside_support"] is False
    assert d["peak_zmp_m"] is None and d["max_foot_lift_m"] is None


def test_infinite_values_are_diverged_too():
    tr = _trace()
    o = metrics.outcome(dataclasses.replace(tr, slip=tr.slip.at[10].set(jnp.inf)), PUSH, SPEC)
    assert bool(o.diverged) and not bool(o.settled) and bool(o.slipped)


def test_feet_off_the_floor_have_no_zmp():
    """ΣF_z = 0 makes the sensor ZMP 0 (the ideal value): those ticks are outside the support and unsettled."""
    tr = _trace()
    fz = tr.fz.at[400:].set(0.0)
    o = metrics.outcome(dataclasses.replace(tr, zmp=tr.zmp.at[400:].set(0.0), fz=fz), PUSH, SPEC)
    assert not bool(o.diverged)
    assert not bool(o.inside_support) and float(o.min_margin) == -np.inf
    assert not bool(o.settled) and np.isnan(float(o.settling_time))
    assert float(o.peak_zmp) == pytest.approx(0.03, rel=0.05)  # from the ticks that had a ZMP
    assert metrics.as_dict(o)["min_support_margin_m"] is None


def test_tolerances_fail_on_nan_and_pass_within():
    tr = _trace(foot_lift=np.full(T_TICKS, 0.01), slip=np.full(T_TICKS, 0.01))
    o = metrics.outcome(tr, PUSH, SPEC)
    assert bool(o.foot_lifted) and bool(o.slipped) and not bool(o.diverged)


def test_per_lane_under_vmap():
    trs = jax.tree.map(lambda a, b: jnp.stack([a, b]), _trace(), _blown_up())
    sc = jax.tree.map(lambda x: jnp.stack([x, x]), PUSH)
    o = metrics.outcomes(trs, sc, SPEC)
    assert np.asarray(o.diverged).tolist() == [False, True]
    assert np.asarray(o.settled).tolist() == [True, False]
    assert np.asarray(o.inside_support).tolist() == [True, False]


def test_compare_table_counts_a_diverged_lane_as_failed(monkeypatch):
    """tune.evaluate (the rows of tune.compare): fractions count the lane as failed, the figures are NaN."""
    trs = jax.tree.map(lambda a, b: jnp.stack([a, b]), _trace(), _blown_up())
    sc = jax.tree.map(lambda x: jnp.stack([x, x]), PUSH)
    monkeypatch.setattr(T, "rollout", lambda *a, **k: trs)
    sim = types.SimpleNamespace(spec=SPEC, mjx_model=types.SimpleNamespace(opt=types.SimpleNamespace(
        timestep=np.float64(SPEC.dt))))  # fmt: skip
    row = T.compare(sim, {"c": None}, sc, 2.0)["c"]
    assert row["diverged"] == 0.5
    assert row["settled"] == 0.5 and row["inside_support"] == 0.5 and row["foot_lifted"] == 0.5
    for k in ("loss", "peak_zmp_m", "rms_zmp_m", "final_zmp_m"):
        assert np.isnan(row[k]), k
    assert row["median_settling_s"] is not None  # over the lane that settled


# ----------------------------------------------------------------------------- humanoid removal summary


def _removal_stub():
    rig = types.SimpleNamespace(origin=np.zeros(2), support=np.array([[0.1, 0.1], [-0.1, -0.1]]),
                                qpos_home=np.array([0.0, 0.0, 0.8]), root_qadr=0,
                                robot=types.SimpleNamespace(m_total=30.0))  # fmt: skip
    return types.SimpleNamespace(options=hsim.RemovalOptions(), rig=rig,
                                 scene=types.SimpleNamespace(box_half=np.array([0.05, 0.05, 0.05])))  # fmt: skip


def _removal_trace(n=2, steps=50) -> Trace:
    """Lanes that removed the box: lifted 0.12 m, set down 0.35 m aside, feet still, pelvis at 0.8 m."""
    box = np.zeros((n, steps, 3))
    box[:, :, 1] = np.linspace(0.0, -0.35, steps)
    box[:, :, 2] = 0.05 + 0.12 * np.sin(np.linspace(0, np.pi, steps))
    box[:, :, 0] = 0.3
    return Trace(
        t=np.tile(np.arange(steps) * 0.002, (n, 1)), zmp=np.zeros((n, steps, 2)), fz=np.full((n, steps), 300.0),
        margin=np.full((n, steps), 0.05), u=np.zeros((n, steps, 2)), force=np.zeros((n, steps, 3)), box=box,
        grip=np.zeros((n, steps)), foot_lift=np.zeros((n, steps)), slip=np.zeros((n, steps)),
        pelvis_z=np.full((n, steps), 0.8), qpos=np.zeros((n, steps, 3)),
    )  # fmt: skip


@pytest.mark.parametrize("field", ["pelvis_z", "qpos", "fz", "box"])
def test_removal_summary_diverged_lane_fell_and_failed(field):
    tr = _removal_trace()
    a = np.array(getattr(tr, field))
    a[1, 20:] = np.nan
    tr = dataclasses.replace(tr, **{field: a})
    res = removal.summarize(_removal_stub(), np.array([[0.3, 0.0], [0.3, 0.0]]), tr, keys=None)
    assert res.diverged.tolist() == [False, True]
    assert res.success.tolist() == [True, False]
    assert res.fell.tolist() == [False, True]
    assert res.peak_zmp_margin[0] == pytest.approx(0.05) and np.isnan(res.peak_zmp_margin[1])


# ----------------------------------------------------------------------------- the exported-program cache


def test_exported_call_is_traced_once_and_keyed(tmp_path, monkeypatch):
    pytest.importorskip("flatbuffers")  # jax.export's serializer
    monkeypatch.setenv("REACH_JAX_CACHE", str(tmp_path))
    calls = []

    def f(x, p):
        calls.append(1)  # runs while tracing only
        return {"y": x * p["s"] + 1.0}

    x, p = jnp.arange(3.0), {"s": jnp.asarray(2.0)}
    out = cache.exported_call("t", f, (x, p), key="k1")
    assert np.allclose(out["y"], [1.0, 3.0, 5.0]) and len(calls) == 1
    assert len(list((tmp_path / "exported").glob("t-*.jaxexport"))) == 1
    out = cache.exported_call("t", f, (x + 1, p), key="k1")  # another value: the same program, from disk
    assert np.allclose(out["y"], [3.0, 5.0, 7.0]) and len(calls) == 1
    cache.exported_call("t", f, (x, p), key="k2")  # another key: traced again
    cache.exported_call("t", f, (jnp.arange(4.0), p), key="k1")  # another shape: traced again
    assert len(calls) == 3
    for path in (tmp_path / "exported").glob("t-*.jaxexport"):
        path.write_bytes(b"truncated")
    out = cache.exported_call("t", f, (x, p), key="k1")  # a broken file is exported again
    assert np.allclose(out["y"], [1.0, 3.0, 5.0]) and len(calls) == 4


def test_exported_call_without_a_serializer_still_computes(tmp_path, monkeypatch):
    monkeypatch.setenv("REACH_JAX_CACHE", str(tmp_path))

    def refuse(*a, **k):
        raise ImportError("no flatbuffers")

    monkeypatch.setattr(jax.export, "export", refuse)
    out = cache.exported_call("t", lambda x: {"y": 2 * x}, (jnp.arange(3.0),), key="")
    assert np.allclose(out["y"], [0.0, 2.0, 4.0]) and not (tmp_path / "exported").exists()
