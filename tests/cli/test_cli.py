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
    assert rc == 1, err  # one target has no posture: the command says so by its exit status
    assert "1 target of 3 (rows 3): no valid posture" in err
    rows = list(csv.DictReader(dst.open()))
    assert len(rows) == 3
    assert [float(rows[i]["x"]) for i in range(3)] == [p[0] for p in pts]
    assert rows[2]["status"] == "UNREACHABLE"
    assert math.isfinite(float(rows[0]["theta1_m"]))
    # A failed row carries its status only: no posture, no hand error, no energy that look like answers.
    assert all(rows[2][k] == "" for k in ("theta1_m", "theta2_rad", "q1_rad", "mm", "hand_error_m"))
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
    with pytest.raises(SystemExit) as e:  # a fixed choice in every command: argparse names the choices
        _run(capsys, "solve", "--target", "0", "0", "0", "--hand", "middle", "--table", str(table_file))
    assert e.value.code == 2 and "invalid choice: 'middle'" in capsys.readouterr().err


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
    for key in ("peak_zmp_m", "final_zmp_m", "settling_time_s", "inside_support", "foot_lifted", "diverged"):
        assert key in rec
    assert rec["inside_support"] is True and rec["foot_lifted"] is False and rec["diverged"] is False
    assert 0.01 < rec["peak_zmp_m"] < 0.14  # the payload moves the ZMP by centimetres, still on the soles
    assert rec["final_zmp_m"] < 0.005  # and the PI compensator brings it back
    assert png.stat().st_size > 10_000  # a real figure, not an empty file


def test_balance_diverged_push_fails_every_check_and_exits_1(capsys):
    """A 1 MN push blows the simulation up (NaN state; the sensor ZMP reads 0 there): reported as diverged, never
    as settled or inside the support; the JSON is strict (null, not NaN) and comes before the exit status 1.
    The same 5 s horizon as the lift above: the exported program is reused."""
    rc, out, err = _run(capsys, "balance", "--scenario", "push", "--force=-1e6", "--duration", "5", "--json")
    rec = json.loads(out)
    assert rc == 1 and "diverged" in err
    assert rec["diverged"] is True
    assert rec["settled"] is False and rec["inside_support"] is False
    assert rec["foot_lifted"] is True and rec["slipped"] is True
    assert rec["peak_zmp_m"] is None and rec["max_foot_lift_m"] is None and rec["settling_time_s"] is None


def test_balance_second_call_loads_the_exported_program(capsys, monkeypatch):
    """The rollout and its metrics are traced once per model and horizon and kept on disk: a second call (here
    with another scenario, which is data) does not trace again."""
    import jax

    pytest.importorskip("flatbuffers")  # jax.export's serializer

    argv = ("balance", "--scenario", "push", "--force", "30", "--duration", "5", "--json")
    assert _run(capsys, *argv)[0] == 0

    exports, export = [], jax.export.export
    monkeypatch.setattr(jax.export, "export", lambda *a, **k: exports.append(a) or export(*a, **k))
    rc, out, err = _run(capsys, *argv[:4], "40", *argv[5:])
    assert rc == 0, err
    assert json.loads(out)["settled"] is True
    assert exports == []


def test_balance_monte_carlo_json(capsys):
    """--monte-carlo: JSON only on stdout, one row per controller, the counts adding up."""
    rc, out, err = _run(capsys, "balance", "--monte-carlo", "3", "--duration", "0.4", "--json")
    assert rc == 0, err
    rec = json.loads(out)
    assert rec["lanes"] == 3 and rec["spread"] == 0.3 and rec["noise_std_m"] == 0.002
    assert list(rec["controllers"]) == ["open-loop", "pi", "damping", "paper", "lqr", "robust"]
    for row in rec["controllers"].values():
        assert row["held"] + row["failures_beyond_limit"] + row["failures_within_limit"] == 3
    assert "random scenarios" in err


def test_balance_choices_match_the_library():
    from reach_jax import _cli_balance
    from reach_jax.balance import presets, scenario
    from reach_jax.balance import tune as T

    assert _cli_balance.SCENARIOS == scenario.PRESETS
    assert set(_cli_balance.CONTROLLERS) == set(T.BASELINES)
    assert _cli_balance.MC_CONTROLLERS == presets.CONTROLLERS


def test_humanoid_controller_choices_match_the_library():
    from reach_jax import _cli_humanoid
    from reach_jax.humanoid import removal
    from reach_jax.humanoid import sim as hsim

    assert _cli_humanoid.CONTROLLERS == removal.CONTROLLERS
    assert _cli_humanoid.PLACES == hsim.PLACES


@pytest.mark.parametrize(
    "argv, msg",
    [
        (("balance", "--gains", "missing.json"), "does not exist"),
        (("balance", "--mass", "-3"), "--mass"),
        (("balance", "--duration", "0"), "--duration 0: must be a number of seconds in (0, 3600]"),
        (("balance", "--duration", "nan"), "--duration nan"),
        (("balance", "--force", "inf"), "--force inf: must be a finite force"),
        (("balance", "--force", "nan"), "--force nan"),
        (("balance", "--noise", "-0.1"), "--noise"),
        (("balance", "--monte-carlo", "0"), "--monte-carlo 0: must be a number of lanes"),
        (("balance", "--monte-carlo", "4", "--spread", "1"), "--spread 1: must be in [0, 1)"),
        (("balance", "--monte-carlo", "4", "--noise", "nan"), "--noise nan"),
        (("identify", "--f1", "1000"), "f0 < f1"),
        (("identify", "--f0", "5", "--f1", "4"), "need 0 < f0 < f1 < 125 Hz"),
        (("identify", "--f0", "0"), "need 0 < f0"),
        (("identify", "--amplitude", "0"), "--amplitude 0: must be a finite number > 0"),
        (("identify", "--amplitude", "nan"), "--amplitude nan"),
        (("identify", "--duration", "-1"), "--duration -1"),
        (("tune", "--lr", "-1"), "--lr -1: must be a finite number > 0"),
        (("tune", "--lr", "0"), "--lr 0"),
        (("tune", "--lr", "nan"), "--lr nan"),
        (("tune", "--steps", "0"), "--steps 0: must be at least 1"),
        (("tune", "--duration", "0"), "--duration 0: must be a number of seconds in (0, 3600]"),
        (("tune", "--eval-duration", "-2"), "--eval-duration -2"),
        (("tune", "--train", "0"), "--train"),
    ],
)
def test_balance_bad_inputs_exit_2(capsys, argv, msg):
    rc, out, err = _run(capsys, *argv)
    assert rc == 2
    assert msg in err and out == ""
    assert err.startswith("reach-jax: error:") and err.count("\n") == 1


@pytest.mark.parametrize("argv", [("balance", "--scenario", "jump"), ("balance", "--controller", "pid")])
def test_balance_unknown_names_are_argparse_choices(capsys, argv):
    with pytest.raises(SystemExit) as e:
        _run(capsys, *argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and "invalid choice" in err and ("lift-release" in err or "open-loop" in err)


# ----------------------------------------------------------------------------- energy objective, motion


def test_solve_energy_objective_uses_less_energy(capsys, table_file):
    """§2.3 from the command line: with a 5 kg payload, the energy-optimal posture costs less (exact measure)."""
    base = ["solve", "--target", "-0.40", "-0.25", "0.10", "--table", str(table_file), "--payload", "5", "--json"]
    base += ["--mm", "0.03"]  # within what the coarse test table's arm reaches for both postures
    rc, out, err = _run(capsys, *base)
    assert rc == 0, err
    disp = json.loads(out)
    assert "payload only changes the posture" in err  # a displacement solve ignores the payload, and says so
    rc, out, err = _run(capsys, *base, "--objective", "energy")
    assert rc == 0, err
    en = json.loads(out)
    assert disp["ok"] and en["ok"], (disp["status"], en["status"])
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


# ----------------------------------------------------------------------------- what a user meets (issue: fresh install)


def test_solve_unreachable_single_target(capsys, table_file):
    """One failed target: JSON has no posture fields, the text says what the status means, exit status 1."""
    argv = ["solve", "--target", "5", "5", "5", "--table", str(table_file)]
    rc, out, err = _run(capsys, *argv, "--json")
    rec = json.loads(out)
    assert rc == 1 and rec["status"] == "UNREACHABLE" and not rec["ok"]
    assert rec["theta"] == [None] * 3 and rec["q_arm_rad"] == [None] * 7
    assert rec["mm"] is None and rec["hand_error_m"] is None and rec["energy"] is None
    rc, out, err = _run(capsys, *argv)
    assert rc == 1 and "UNREACHABLE: no pelvis posture" in out and "pelvis height" not in out


def test_csv_with_byte_order_mark(capsys, tmp_path, table_file):
    """Excel's "CSV UTF-8" starts with a byte-order mark: the header still reads as x,y,z."""
    src = tmp_path / "excel.csv"
    src.write_bytes("x,y,z\r\n-0.40,-0.25,0.10\r\n".encode("utf-8-sig"))
    rc, out, err = _run(capsys, "solve", "--targets", str(src), "--table", str(table_file), "--json")
    assert rc == 0, err
    assert json.loads(out)[0]["target_m"] == [-0.4, -0.25, 0.1]


@pytest.mark.parametrize("kind", ["binary", "folder"])
def test_csv_binary_or_folder_is_one_line(capsys, tmp_path, table_file, kind):
    src = tmp_path / "in"
    if kind == "binary":
        src.write_bytes(bytes(range(256)) * 4)
    else:
        src.mkdir()
    rc, out, err = _run(capsys, "solve", "--targets", str(src), "--table", str(table_file))
    assert rc == 2 and out == ""
    assert err.startswith("reach-jax: error:") and err.count("\n") == 1
    assert ("not a UTF-8 text CSV" if kind == "binary" else "is a folder") in err


OUTPUTS = [
    ("solve", "--out", ["solve", "--target", "0.3", "-0.3", "0.5"], "_solve"),
    ("motion", "--plot", ["motion", "--target", "0.3", "-0.3", "0.5"], "_motion"),
    ("table", "--out", ["table"], "_table"),
    ("bench", "--save", ["bench", "posture"], "_bench"),
    ("bench", "--plot", ["bench", "posture"], "_bench"),
    ("balance", "--plot", ["balance"], "balance"),
    ("tune", "--out", ["tune"], "tune"),
    ("humanoid", "--render", ["humanoid", "--target", "0.3", "-0.15", "0.5"], "humanoid_cmd"),
    ("remove-obstacle", "--video", ["remove-obstacle", "--at", "0.3", "-0.1"], "remove_cmd"),
    ("remove-obstacle", "--frame", ["remove-obstacle", "--at", "0.3", "-0.1"], "remove_cmd"),
    ("remove-obstacle", "--plot", ["remove-obstacle", "--at", "0.3", "-0.1"], "remove_cmd"),
    ("remove-obstacle", "--replay", ["remove-obstacle", "--at", "0.3", "-0.1"], "remove_cmd"),
]


@pytest.mark.parametrize("cmd, flag, argv, handler", OUTPUTS, ids=[f"{o[0]}{o[1]}" for o in OUTPUTS])
def test_output_into_missing_folder_fails_before_work(capsys, tmp_path, monkeypatch, cmd, flag, argv, handler):
    """A file to write in a folder that does not exist is refused in one line before any work starts."""
    from reach_jax import _cli_balance, _cli_humanoid, cli

    def work(*_):
        raise AssertionError("the work started before the output path was checked")

    for mod in (cli, _cli_balance, _cli_humanoid):
        if hasattr(mod, handler):
            monkeypatch.setattr(mod, handler, work)
    path = tmp_path / "no" / "such" / "out.file"
    rc, out, err = _run(capsys, *argv, flag, str(path))
    assert rc == 2 and out == ""
    assert err.startswith("reach-jax: error:") and err.count("\n") == 1
    assert f"{flag} {path}: folder" in err and "does not exist" in err


INPUT_OPTIONS = {"targets", "gains", "table", "play"}  # files the commands read


def test_every_file_option_is_checked_before_work():
    """Each path option of each command is an input, or an output checked by ``_check_outputs`` and covered by
    ``OUTPUTS`` above: a new output flag cannot skip the check unnoticed."""
    import argparse
    import pathlib

    from reach_jax import cli

    sub = next(a for a in cli._parser()._actions if isinstance(a, argparse._SubParsersAction))
    outputs = set()
    for cmd, parser in sub.choices.items():
        for a in parser._actions:
            if a.type is pathlib.Path:
                name = a.dest
                assert name in INPUT_OPTIONS or name in cli.OUTPUT_OPTIONS, (cmd, name)
                if name not in INPUT_OPTIONS:
                    outputs.add((cmd, "--" + name))
    covered = {o[:2] for o in OUTPUTS}
    assert outputs <= covered, outputs - covered


def test_output_is_a_folder(capsys, tmp_path, table_file):
    rc, _, err = _run(capsys, "solve", "--target", "0.3", "-0.3", "0.5", "--out", str(tmp_path))
    assert rc == 2 and "is a folder" in err


def test_table_out_writes_the_name_given(capsys, tmp_path, monkeypatch, small_table):
    """No silent ``.npz`` suffix: the file is where the user said, and the command says so."""
    import reach_jax as rj

    monkeypatch.setattr(rj, "reach_table", lambda robot, hand: small_table)
    dst = tmp_path / "right_table"
    rc, out, err = _run(capsys, "table", "--out", str(dst))
    assert rc == 0, err
    assert dst.is_file() and not dst.with_suffix(".npz").exists()
    assert f"wrote {dst}" in out
    back = rj.load_table(dst)
    assert np.array_equal(np.asarray(back.mm), np.asarray(small_table.mm))


def test_version(capsys):
    from importlib.metadata import version

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"reach-jax {version('reach_jax')}"


@pytest.mark.parametrize(
    "extra, needle",
    [
        (["--energy-weight", "-1", "--objective", "weighted"], "--energy-weight must be a finite number ≥ 0, got -1"),
        (["--theta0", "0", "120", "0"], "θ2 (rad) = 2.0944 lies outside the robot's bounds [-1.2, 1.2]"),
        (["--weights", "1", "-0.04", "1"], "weights: must be > 0, got -0.04"),
    ],
)
def test_unchecked_parameters_are_refused(capsys, table_file, extra, needle):
    rc, out, err = _run(capsys, "solve", "--target", "0.3", "-0.3", "0.5", "--table", str(table_file), *extra)
    assert rc == 2 and out == "" and needle in err
    assert "np.float" not in err  # numbers print as numbers, not as NumPy reprs


def test_solver_options_refuse_bad_values():
    for kw, needle in [
        ({"max_iter": -5}, "SolverOptions.max_iter must be an integer ≥ 1, got -5"),
        ({"energy_weight": -1.0}, "SolverOptions.energy_weight must be a number ≥ 0"),
        ({"max_step": 0.0}, "SolverOptions.max_step must be a number > 0"),
        ({"damping": float("nan")}, "SolverOptions.damping"),
    ]:
        with pytest.raises(rj.ReachJaxError, match=needle):
            rj.SolverOptions(**kw)
    with pytest.raises(rj.ReachJaxError, match="ArmIKOptions.n_iter must be an integer ≥ 0"):
        rj.ArmIKOptions(n_iter=-1)


def test_payload_note_printed_once(capsys, table_file):
    rc, _, err = _run(capsys, "solve", "--target", "-0.40", "-0.25", "0.10", "--table", str(table_file),
                      "--payload", "5")  # fmt: skip
    assert rc == 0 and err.count("--payload only changes the posture") == 1


def test_one_target_is_singular(capsys, tmp_path, table_file):
    src = tmp_path / "one.csv"
    src.write_text("-0.40,-0.25,0.10\n")
    rc, out, _ = _run(capsys, "solve", "--targets", str(src), "--table", str(table_file))
    assert rc == 0 and "1 target in" in out and "1 targets" not in out


def test_motion_plot_is_dense_whatever_samples(capsys, tmp_path, table_file, monkeypatch):
    """The plotted curve has PLOT_SAMPLES points even for --samples 3 (a coarse polyline hides singular dips)."""
    from reach_jax import cli, plotting

    seen = {}
    monkeypatch.setattr(plotting, "plot_motion", lambda path, m, printed: seen.update(dense=m, printed=printed))
    rc, _, err = _run(capsys, "motion", "--target", "-0.40", "-0.25", "0.10", "--table", str(table_file),
                      "--samples", "3", "--plot", str(tmp_path / "m.png"))  # fmt: skip
    assert rc == 0, err
    assert seen["dense"]["mm"].shape == (cli.PLOT_SAMPLES,) and seen["printed"]["mm"].shape == (3,)
    # The printed samples lie on the dense curve (same motion, same end points).
    assert np.isclose(seen["dense"]["mm"][0], seen["printed"]["mm"][0], rtol=1e-5)
    assert np.isclose(seen["dense"]["mm"][-1], seen["printed"]["mm"][-1], rtol=1e-5)
    # A dense curve never shows less than the sparse one's minimum (it can only find deeper dips).
    assert seen["dense"]["mm"].min() <= seen["printed"]["mm"].min() + 1e-7


def test_motion_of_unreachable_target_exits_1_without_plot(capsys, tmp_path, table_file):
    png = tmp_path / "m.png"
    rc, out, err = _run(capsys, "motion", "--target", "5", "5", "5", "--table", str(table_file), "--plot", str(png),
                        "--json")  # fmt: skip
    assert rc == 1 and not png.exists()
    rec = json.loads(out)
    assert rec["status"] == "UNREACHABLE" and "timeline" not in rec and "no plot" in err


def test_every_option_has_help_and_names_are_fixed_choices():
    """Every option says what it is for; --hand is the same fixed choice in every command that has it."""
    import argparse

    from reach_jax.cli import _parser

    sub = next(a for a in _parser()._actions if isinstance(a, argparse._SubParsersAction))
    missing = []
    for cmd, p in sub.choices.items():
        for a in p._actions:
            if isinstance(a, argparse._HelpAction) or a.help == argparse.SUPPRESS:
                continue
            if not a.help:
                missing.append(f"{cmd} {'/'.join(a.option_strings) or a.dest}")
            if "--hand" in a.option_strings:
                assert tuple(a.choices) == ("right", "left"), cmd
    assert not missing, f"options without help: {missing}"


def test_solve_refine_flag(capsys, table_file):
    """--refine reaches select_postures and the JSON record; with an energy objective it is refused before work."""
    rc, out, err = _run(capsys, "solve", "--target", "0.4", "-0.3", "1.0", "--mm", "0.04", "--table", str(table_file),
                        "--refine", "failed", "--json")  # fmt: skip
    assert rc == 0, err
    assert json.loads(out)["refine"] == "failed"
    rc, out, err = _run(capsys, "solve", "--target", "0.4", "-0.3", "1.0", "--refine", "all", "--objective", "energy")
    assert rc == 2 and "--refine all needs --objective displacement" in err and out == ""
