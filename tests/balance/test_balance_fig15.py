"""The paper's Fig. 15 timeline (§4.2) on the DRC-Hubo pendulum in MJX: the hand grasps the debris at 12 s, has
lifted it (3 kg) completely at 27 s and releases it at 37 s (``scenario.fig15``).

What the paper reports, qualitatively: after each event the ZMP moves, and the PI compensator brings it back to
zero; the release moves it the way the grasp did ("forward" there). Open loop, the same timeline leaves the
payload's offset in place, so the return is the controller's doing, not the plant's. The event metric itself is
checked on a trace whose answer is known in closed form.
"""

import math

import jax
import numpy as np
import pytest

from reach_jax.balance import metrics, model, rollout, scenario
from reach_jax.balance import tune as T
from reach_jax.errors import InvalidParameterError

EVENTS = scenario.FIG15_EVENTS
SETTLED = ("grasp", "lifted", "release")  # a step of the hand force; "lift" is the 7 s ramp of the weight


@pytest.fixture(scope="module")
def runs():
    sim = model.make_sim()
    ctrls = T.baseline_controllers(sim, names=("paper", "open-loop"))
    s = scenario.fig15(mass=3.0)
    run = lambda c: jax.tree.map(np.asarray, rollout.rollout(sim, c, s, scenario.FIG15_DURATION))  # noqa: E731
    traces = {n: run(c) for n, c in ctrls.items()}
    table = {n: {e["event"]: e for e in metrics.event_responses(tr.t, tr.zmp, EVENTS, scenario.FIG15_DURATION)}
             for n, tr in traces.items()}  # fmt: skip
    return traces, table


def test_paper_controller_returns_the_zmp_to_zero_after_each_event(runs):
    traces, table = runs
    tr, ev = traces["paper"], table["paper"]
    assert np.all(np.isfinite(tr.zmp)) and np.all(np.isfinite(tr.u))
    assert np.min(tr.margin) > 0.0, "the ZMP left the support polygon"
    assert np.max(tr.foot_lift) < 1e-3
    for name in SETTLED:
        e = ev[name]
        assert e["peak_m"] > 0.005, f"{name}: no visible ZMP response ({e['peak_m']:.4f} m)"
        assert math.isfinite(e["settled_s"]) and e["settled_s"] < 5.0, f"{name}: not back within 3 mm ({e})"
        assert e["final_m"] < 1e-3, f"{name}: ZMP {e['final_m']:.4f} m at the end of the window"
    # during the ramp the PI lags the growing load by a bounded offset, which it removes once the load stops
    assert ev["lift"]["final_m"] < 0.01 and ev["lift"]["peak_m"] < 0.06


def test_open_loop_keeps_the_payloads_offset(runs):
    _, table = runs
    for name in ("grasp", "lifted"):
        paper, open_ = table["paper"][name]["final_m"], table["open-loop"][name]["final_m"]
        assert open_ > 0.01 and open_ > 20 * paper, f"{name}: open loop {open_:.4f} m, paper {paper:.4f} m"
        assert math.isnan(table["open-loop"][name]["settled_s"])


def test_release_moves_the_zmp_the_way_the_grasp_did(runs):
    traces, table = runs
    tr = traces["paper"]
    signs = []
    for name in ("grasp", "release"):
        t0 = table["paper"][name]["t_s"]
        w = (tr.t >= t0) & (tr.t < t0 + 1.5)
        x = tr.zmp[w, 0][np.argmax(np.abs(tr.zmp[w, 0]))]
        assert abs(x) > 0.005
        signs.append(np.sign(x))
    assert signs[0] == signs[1]


def test_event_responses_on_a_closed_form_trace():
    """Two events, each a jump of the ZMP to A that decays as A·exp(−t/τ): the peak is A right at the event,
    and ‖ZMP‖ ≤ band from τ·ln(A/band) on (to the sample); a window that ends offset never settles."""
    dt, tau, band = 0.001, 0.4, 0.003
    t = np.arange(0, 6, dt)
    x = np.where(t >= 1, 0.02 * np.exp(-(t - 1) / tau), 0.0)
    x = x + np.where(t >= 3, 0.04 * np.exp(-(t - 3) / tau), 0.0)
    x = x + np.where(t >= 5, 0.01, 0.0)  # a lasting offset from 5 s
    zmp = np.stack([x, 0 * t], -1)
    ev = metrics.event_responses(t, zmp, (("a", 1.0), ("b", 3.0), ("c", 5.0)), end=6.0, band=band, tail=0.5)
    assert [e["event"] for e in ev] == ["a", "b", "c"]
    a, b, c = ev
    assert a["peak_m"] == pytest.approx(0.02) and a["t_peak_s"] == pytest.approx(0.0, abs=dt)
    assert a["settled_s"] == pytest.approx(tau * np.log(0.02 / band), abs=2 * dt)
    tail_b = 0.04 * np.exp(-(t[(t >= 3) & (t < 5)] - 3) / tau) + 0.02 * np.exp(-(t[(t >= 3) & (t < 5)] - 1) / tau)
    assert b["peak_m"] == pytest.approx(tail_b.max())
    assert b["settled_s"] == pytest.approx(tau * np.log(tail_b.max() / band), abs=0.01)
    assert math.isnan(c["settled_s"]) and c["final_m"] == pytest.approx(0.01, abs=1e-4)
    with pytest.raises(InvalidParameterError):
        metrics.event_responses(t, zmp, (("late", 7.0),), end=8.0)
