"""``reach-jax humanoid`` and ``reach-jax remove-obstacle`` from the command line."""

import json

import numpy as np
import pytest

from reach_jax import cli
from reach_jax.humanoid import assets

pytestmark = pytest.mark.skipif(
    not assets.available(), reason='Menagerie models not installed: pip install -e ".[humanoid]"'
)


def test_humanoid_json_and_picture(tmp_path, capsys):
    from reach_jax.humanoid import render

    picture = tmp_path / "posture.png"
    argv = ["humanoid", "--robot", "g1", "--target", "0.30", "-0.15", "0.50", "--json"]
    can_render = render.render_available()
    if can_render:
        argv += ["--render", str(picture)]
    assert cli.main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["robot"] == "unitree_g1" and len(out["theta"]) == 3
    assert out["status"] in ("CONVERGED", "BOUND_LIMITED")
    assert out["mujoco"]["hand_error"] < 0.01 and out["mujoco"]["foot_drift"] < 0.005
    assert out["mujoco"]["com_margin"] > 0
    assert len(out["qpos"]) == 36
    if can_render:
        import matplotlib.image as mpimg

        img = mpimg.imread(picture)
        assert img.shape[:2] == (480, 640) and float(np.std(img)) > 0.02


@pytest.mark.parametrize(
    "argv, message",
    [
        (["remove-obstacle", "--robot", "g1", "--at", "0.3", "-0.1", "--mass", "-1"], "must be > 0"),
        (["remove-obstacle", "--robot", "g1", "--at", "0.3", "-0.1", "--segment", "0"], "must be > 0"),
    ],
)
def test_remove_obstacle_bad_input(argv, message, capsys):
    assert cli.main(argv) == 2
    assert message in capsys.readouterr().err


def test_humanoid_unknown_robot_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["humanoid", "--robot", "talos", "--target", "0", "0", "0"])
    assert e.value.code == 2


def test_remove_obstacle_json_is_strict_json(capsys, monkeypatch):
    """``remove-obstacle --json`` prints one strict JSON document on stdout, a diverged run's NaN metrics as null,
    and exits 1 when the box was not removed (the rollout is stubbed: the command's output path is under test)."""
    from types import SimpleNamespace

    from reach_jax.humanoid import removal
    from reach_jax.humanoid import sim as hsim

    nan = float("nan")
    res = SimpleNamespace(success=np.array([False]), fell=np.array([True]), diverged=np.array([True]),
                          box_final=np.array([[0.3, -0.1, nan]]), lifted=np.array([nan]),
                          peak_zmp_margin=np.array([nan]), max_foot_lift=np.array([nan]), max_slip=np.array([nan]),
                          keys=SimpleNamespace(status=np.array([[0, 0, 1, 1, 0, 0]])),
                          sim=SimpleNamespace(options=SimpleNamespace(foot_tol=0.01, lift=0.12)))  # fmt: skip
    monkeypatch.setattr(hsim, "make_sim", lambda *a, **k: None)
    monkeypatch.setattr(removal, "named_controller", lambda *a, **k: None)
    monkeypatch.setattr(removal, "remove_obstacles", lambda *a, **k: res)
    rc = cli.main(["remove-obstacle", "--robot", "g1", "--at", "0.3", "-0.1", "--json"])
    out = capsys.readouterr().out
    doc = json.loads(out)  # the whole of stdout, nothing before or after it
    assert rc == 1
    assert doc["diverged"] is True and doc["success"] is False and doc["outcome"] == "diverged"
    assert doc["box_lifted_m"] is None and doc["box_final_m"][2] is None
    assert doc["key_status"] == [0, 0, 1, 1, 0, 0]
