"""The reach-jax command: results, files, and one-line errors with exit status 2."""

import csv
import json
import math

import numpy as np
import pytest

import reach_jax as rj
from reach_jax.cli import main


@pytest.fixture(scope="module")
def table_file(tmp_path_factory, small_table):
    path = tmp_path_factory.mktemp("tables") / "right.npz"
    rj.save_table(small_table, path)
    return path


def _run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_solve_one_target_json(capsys, table_file, robot):
    rc, out, err = _run(
        capsys, "solve", "--target", "-0.40", "-0.25", "0.10", "--mm", "0.04", "--table", str(table_file), "--json"
    )
    assert rc == 0, err
    rec = json.loads(out)
    assert rec["status"] in ("CONVERGED", "BOUND_LIMITED")
    assert rec["mm"] >= 0.04 * 0.98
    # The reported posture really puts the shoulder at l0 from the target (eq. 2.7.2).
    P = np.asarray(rj.shoulder_position(np.asarray(rec["theta"]), robot.astype(np.float32), "right"))
    assert abs(np.linalg.norm(np.array(rec["target_m"]) - P) - rec["l0_m"]) < 1e-4


def test_solve_pretty(capsys, table_file):
    rc, out, _ = _run(capsys, "solve", "--target", "-0.40", "-0.25", "0.10", "--table", str(table_file))
    assert rc == 0
    assert "status" in out and "pelvis height" in out and "manipulability" in out


def test_solve_batch_csv(capsys, tmp_path, table_file):
    src = tmp_path / "points.csv"
    pts = [(-0.4, -0.25, 0.1), (0.3, -0.3, 0.5), (5.0, 5.0, 5.0)]
    src.write_text("x,y,z\n" + "\n".join(",".join(map(str, p)) for p in pts) + "\n")
    dst = tmp_path / "postures.csv"
    rc, out, err = _run(
        capsys, "solve", "--targets", str(src), "--mm", "0.04", "--table", str(table_file), "--out", str(dst)
    )
    assert rc == 0, err
    rows = list(csv.DictReader(dst.open()))
    assert len(rows) == 3
    assert [float(rows[i]["x"]) for i in range(3)] == [p[0] for p in pts]
    assert rows[2]["status"] == "UNREACHABLE"
    assert math.isfinite(float(rows[0]["theta1_m"]))
    assert "3 targets" in out


@pytest.mark.parametrize(
    "content, needle",
    [
        ("x,y\n1,2\n", "header must be x,y,z"),
        ("x,y,z\n1,2\n", "expected 3 columns"),
        ("1,2,3\n4,5,six\n", "line 2: not a number: 'six'"),
        ("x,y,z\n", "no targets"),
        ("", "empty file"),
    ],
)
def test_solve_bad_csv(capsys, tmp_path, table_file, content, needle):
    src = tmp_path / "bad.csv"
    src.write_text(content)
    rc, out, err = _run(capsys, "solve", "--targets", str(src), "--table", str(table_file))
    assert rc == 2
    assert err.startswith("reach-jax: error:") and needle in err
    assert err.count("\n") == 1 and out == ""


def test_solve_missing_file(capsys, table_file):
    rc, _, err = _run(capsys, "solve", "--targets", "does/not/exist.csv", "--table", str(table_file))
    assert rc == 2 and "no such file" in err and err.count("\n") == 1


def test_solve_unknown_hand(capsys, table_file):
    rc, _, err = _run(capsys, "solve", "--target", "0", "0", "0", "--hand", "middle", "--table", str(table_file))
    assert rc == 2 and "unknown hand 'middle'" in err


def test_solve_table_for_other_hand(capsys, table_file):
    rc, _, err = _run(capsys, "solve", "--target", "0.3", "0.3", "0.5", "--hand", "left", "--table", str(table_file))
    assert rc == 2 and "right hand" in err


def test_solve_orientation_outside_table(capsys, table_file):
    rc, _, err = _run(
        capsys, "solve", "--target", "0.3", "-0.3", "0.5", "--orientation", "0", "80", "0", "--table", str(table_file)
    )
    assert rc == 2 and "orientation" in err


def test_solve_bad_mm(capsys, table_file):
    rc, _, err = _run(capsys, "solve", "--target", "0.3", "-0.3", "0.5", "--mm", "-1", "--table", str(table_file))
    assert rc == 2 and "mm_des" in err


# ----------------------------------------------------------------------------- balance


def test_balance_lift_json_and_plot(capsys, tmp_path):
    png = tmp_path / "zmp.png"
    rc, out, err = _run(capsys, "balance", "--scenario", "lift", "--mass", "5", "--duration", "5", "--json",
                        "--plot", str(png))  # fmt: skip
    assert rc == 0, err
    rec = json.loads(out)
    for key in ("peak_zmp_m", "final_zmp_m", "settling_time_s", "inside_support", "foot_lifted"):
        assert key in rec
    assert rec["inside_support"] is True and rec["foot_lifted"] is False
    assert 0.01 < rec["peak_zmp_m"] < 0.14  # the payload moves the ZMP by centimetres, still on the soles
    assert rec["final_zmp_m"] < 0.005  # and the PI compensator brings it back
    assert png.stat().st_size > 10_000  # a real figure, not an empty file


@pytest.mark.parametrize(
    "argv, msg",
    [
        (("balance", "--scenario", "jump"), "unknown scenario"),
        (("balance", "--controller", "pid"), "unknown controller"),
        (("balance", "--gains", "missing.json"), "does not exist"),
        (("balance", "--mass", "-3"), "--mass"),
        (("identify", "--f1", "1000"), "f0 < f1"),
    ],
)
def test_balance_bad_inputs_exit_2(capsys, argv, msg):
    rc, out, err = _run(capsys, *argv)
    assert rc == 2
    assert msg in err and out == ""


# ----------------------------------------------------------------------------- energy objective, motion


def test_solve_energy_objective_uses_less_energy(capsys, table_file):
    """§2.3 from the command line: with a 5 kg payload, the energy-optimal posture costs less (exact measure)."""
    base = ["solve", "--target", "-0.40", "-0.25", "0.10", "--table", str(table_file), "--payload", "5", "--json"]
    rc, out, err = _run(capsys, *base)
    assert rc == 0, err
    disp = json.loads(out)
    assert "payload only changes the posture" in err  # a displacement solve ignores the payload, and says so
    rc, out, err = _run(capsys, *base, "--objective", "energy")
    assert rc == 0, err
    en = json.loads(out)
    assert disp["ok"], disp["status"]
    # The pelvis solve must succeed; with the coarse test table the arm may miss mm_des by a little
    # (MM_SHORTFALL), which does not change the energy of the pelvis posture being compared.
    assert en["status"] in ("CONVERGED", "BOUND_LIMITED", "MM_SHORTFALL"), en["status"]
    assert en["objective"] == "energy" and en["energy_measure"] == "positive"
    # The smoothing of the solver's objective (2 J) can cost at most 6 J over the round trip.
    assert en["energy"] <= disp["energy"] + 6.0
    assert en["energy"] < 0.9 * disp["energy"]  # and here it saves a lot (the displacement posture squats)


def test_solve_bad_payload(capsys, table_file):
    rc, _, err = _run(capsys, "solve", "--target", "0.3", "-0.3", "0.5", "--payload", "-2", "--table", str(table_file))
    assert rc == 2 and "--payload" in err


def test_motion_json(capsys, table_file, robot):
    rc, out, err = _run(
        capsys, "motion", "--target", "-0.40", "-0.25", "0.10", "--table", str(table_file), "--samples", "5", "--json"
    )
    assert rc == 0, err
    rec = json.loads(out)
    assert rec["ok"] and len(rec["timeline"]) == 5
    first, last = rec["timeline"][0], rec["timeline"][-1]
    assert first["t_s"] == 0.0 and math.isclose(last["t_s"], rec["duration_s"], rel_tol=1e-6)
    assert np.allclose(first["theta"], 0.0, atol=1e-7) and np.allclose(first["q_arm_rad"], 0.0, atol=1e-7)
    # The motion ends with the hand on the target (forward kinematics of the final sample).
    assert np.linalg.norm(np.array(last["hand_m"]) - np.array(rec["target_m"])) < 1e-3
    # Peak pelvis-height speed of the sinusoid respects the default 0.15 m/s limit.
    dh = abs(last["theta"][0] - first["theta"][0])
    assert math.pi * dh / (2 * rec["duration_s"]) <= 0.15 + 1e-6


def test_motion_bad_samples(capsys, table_file):
    rc, _, err = _run(capsys, "motion", "--target", "0.3", "-0.3", "0.5", "--samples", "1", "--table", str(table_file))
    assert rc == 2 and "--samples" in err
