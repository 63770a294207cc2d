"""``reach-jax bench``: every figure of ``bench all --quick`` is produced and finite, and reach_jax and each peer
agree on the answers they were timed on (issue 7). Timings are not asserted: they are figures, not tests."""

import copy
import json
import math

import jax
import pytest

from reach_jax.bench import suite
from reach_jax.cli import main


@pytest.fixture(scope="module")
def quick_all(tmp_path_factory):
    """One ``reach-jax bench all --quick`` run through the CLI, with its JSON file and its plot."""
    out = tmp_path_factory.mktemp("bench")
    save, plot = out / "bench.json", out / "scaling.png"
    rc = main(["bench", "all", "--quick", "--save", str(save), "--plot", str(plot)])
    return rc, json.loads(save.read_text()), plot


def test_bench_all_quick_produces_every_figure(quick_all):
    rc, res, _ = quick_all
    assert rc == 0, res["problems"]
    assert res["problems"] == []
    assert set(res["results"]) == set(suite.BENCHMARKS)
    for what, r in res["results"].items():
        env = r["env"]
        assert env["jax"] == jax.__version__ and env["device"] and env["date"], what
        assert r["rows"], what
        for row in r["rows"]:
            assert math.isfinite(row["per_s"]) and row["per_s"] > 0, (what, row)
            assert math.isfinite(row["median_s"]) and row["min_s"] <= row["median_s"] <= row["max_s"], (what, row)
            assert row["compile_s"] is None or (math.isfinite(row["compile_s"]) and row["compile_s"] >= 0)
    names = {row["name"] for row in res["results"]["posture"]["rows"]}
    expected = {"solve_pelvis", "solve_pelvis 1 start/8 it", "scipy SLSQP loop", "scipy least_squares (KKT)",
                "naive jit(vmap) LM", "optimistix LM, vmapped"}  # fmt: skip
    assert expected <= names
    assert any(n.startswith("brute force") for n in names)
    units = {row["unit"] for r in res["results"].values() for row in r["rows"]}
    assert {"targets/s", "steps/s", "cells/s"} <= units


def test_bench_all_quick_peers_agree(quick_all):
    _, res, _ = quick_all
    agree = res["results"]["posture"]["agreement"]
    for peer in ("scipy SLSQP loop", "scipy least_squares (KKT)", "optimistix LM, vmapped", "naive jit(vmap) LM"):
        a = agree[peer]
        assert a["both_ok"] >= 4 and a["same_minimum"] >= 0.75 * a["both_ok"], (peer, a)
        assert a["max_abs_dtheta"] < 1e-3, (peer, a)  # float32 reach_jax against float64 SciPy
    brute = [a for k, a in agree.items() if k.startswith("brute force") and "both_ok" in a]
    assert len(brute) >= 2
    assert brute[-1]["median_abs_dtheta"] < brute[0]["median_abs_dtheta"]  # a finer grid is more accurate
    rollout = res["results"]["rollout"]["agreement"]
    assert rollout["max_abs_dzmp_m"] < 1e-3  # the MJX lane replayed in C MuJoCo
    ratios = res["results"]["posture"]["ratios"]
    assert ratios and all(math.isfinite(v) and v > 0 for v in ratios.values())


def test_bench_all_quick_floor_and_plot(quick_all):
    _, res, plot = quick_all
    for what in ("posture", "full"):
        fl = res["results"][what]["floor"]
        assert fl["flops_per_lane"] > 0 and fl["bytes_per_lane"] > 0, fl
        assert fl["measured_over_floor"] >= 1.0, fl  # nothing beats the device's own ceilings
        assert fl["ceilings"]["matmul_flops_per_s"] > 0 and fl["ceilings"]["copy_bytes_per_s"] > 0
    assert plot.stat().st_size > 10_000  # a real figure, not an empty canvas


def test_check_reports_bad_figures():
    """The checks behind ``bench all`` are not vacuous: a NaN, a zero rate and a disagreement are each caught."""
    row = dict(name="x", batch=1, compile_s=0.1, median_s=1.0, min_s=1.0, max_s=1.0, per_s=1.0, unit="targets/s",
               work=1, note="", group="posture", peer=False)  # fmt: skip
    agree = {"p": {"both_ok": 10, "same_minimum": 10, "max_abs_dtheta": 1e-6}}
    good = {"rows": [row], "ratios": {"a": 2.0}, "agreement": agree, "floor": None}
    assert suite.check("posture", good) == []
    bad = copy.deepcopy(good)
    bad["rows"][0]["per_s"] = float("nan")
    assert any("per_s" in p for p in suite.check("posture", bad))
    bad = copy.deepcopy(good)
    bad["rows"][0]["compile_s"] = float("inf")
    assert any("compile_s" in p for p in suite.check("posture", bad))
    bad = copy.deepcopy(good)
    bad["agreement"]["p"]["same_minimum"] = 3
    assert any("3/10" in p for p in suite.check("posture", bad))
    bad = copy.deepcopy(good)
    bad["agreement"]["p"]["max_abs_dtheta"] = 0.1
    assert any("max |Δθ|" in p for p in suite.check("posture", bad))
    assert any("no figures" in p for p in suite.check("table", {"rows": [], "mm_finite": True,
                                                                 "reachable_fraction": 0.5}))  # fmt: skip


def test_bench_bad_inputs(capsys):
    assert main(["bench", "posture", "--batch", "0"]) == 2
    assert "--batch" in capsys.readouterr().err
    assert main(["bench", "tune", "--steps", "0"]) == 2
    assert "--steps" in capsys.readouterr().err
    assert main(["bench", "rollout", "--duration", "-1"]) == 2
    assert "--duration" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["bench", "nonsense"])


@pytest.mark.skipif(any(d.platform == "gpu" for d in jax.devices()), reason="this machine has a GPU")
def test_bench_device_gpu_without_gpu_is_a_clear_error(capsys):
    """Asking for the GPU where there is none names the problem instead of benchmarking the CPU."""
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "reach_jax.cli", "bench", "table", "--quick", "--device", "gpu"],
                       capture_output=True, text=True, timeout=300)  # fmt: skip
    assert p.returncode == 2, p.stderr
    assert "--device gpu" in p.stderr


def test_save_helpers_refuse_a_bad_folder_and_write_the_environment(tmp_path):
    """The ``--save`` helpers of ``benchmarks/*.py``: a folder that does not exist is an argparse error (exit 2),
    and the file written holds the result beside the environment a figure needs (device, versions)."""
    import argparse

    from reach_jax.bench.timing import check_save, save_json

    p = argparse.ArgumentParser()
    with pytest.raises(SystemExit) as e:
        check_save(p, str(tmp_path / "missing" / "out.json"))
    assert e.value.code == 2
    check_save(p, None)  # no --save: nothing to check
    out = tmp_path / "out.json"
    check_save(p, str(out))
    save_json(str(out), {"rows": [{"batch": 3}]})
    got = json.loads(out.read_text())
    assert got["rows"] == [{"batch": 3}] and got["env"]["jax"] == jax.__version__ and "device" in got["env"]
