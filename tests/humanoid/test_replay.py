"""The removal replay file (reach_jax.humanoid.replay): what is saved is what is read, and other files are refused.
The replay of a real removal is checked against that removal's own results in test_humanoid_removal.py."""

import numpy as np
import pytest

from reach_jax.errors import InvalidParameterError
from reach_jax.humanoid import replay as R


def _replay(T=12, nq=5):
    rng = np.random.default_rng(0)
    return R.Replay(robot="Unitree G1", hand="right", mass=3.0, success=True, t=np.arange(T) * 0.01,
                    qpos=rng.normal(size=(T, nq)), box=rng.normal(size=(T, 3)), box_half=np.array([0.1, 0.1, 0.2]),
                    grip=np.linspace(0, 1, T), zmp=rng.normal(size=(T, 2)), margin=rng.normal(size=T),
                    support=np.array([[0.1, -0.1], [0.1, 0.1], [-0.1, 0.1], [-0.1, -0.1]]))  # fmt: skip


def test_saved_replay_reads_back_the_same(tmp_path):
    r = _replay()
    path = R.save_replay(tmp_path / "run.replay", r)  # any suffix: the name is kept as given
    assert path.name == "run.replay" and path.is_file()
    back = R.load_replay(path)
    for f in ("robot", "hand", "mass", "success"):
        assert getattr(back, f) == getattr(r, f)
    for f in ("t", "qpos", "box", "box_half", "grip", "zmp", "margin", "support"):
        np.testing.assert_array_equal(getattr(back, f), getattr(r, f))


def test_other_files_are_refused(tmp_path):
    with pytest.raises(InvalidParameterError, match="no such file"):
        R.load_replay(tmp_path / "missing.npz")
    (tmp_path / "text.npz").write_text("not numpy")
    with pytest.raises(InvalidParameterError, match="not a removal replay"):
        R.load_replay(tmp_path / "text.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(InvalidParameterError, match="not a removal replay"):
        R.load_replay(tmp_path / "other.npz")
    r = _replay()
    R.save_replay(tmp_path / "v.npz", r)
    z = dict(np.load(tmp_path / "v.npz"))
    np.savez(tmp_path / "v2.npz", **{**z, "version": np.array(R.VERSION + 1)})
    with pytest.raises(InvalidParameterError, match="version"):
        R.load_replay(tmp_path / "v2.npz")
    np.savez(tmp_path / "short.npz", **{**z, "zmp": z["zmp"][:-1]})
    with pytest.raises(InvalidParameterError, match="lengths"):
        R.load_replay(tmp_path / "short.npz")
    np.save(tmp_path / "array.npy", np.zeros(3))  # one array, not an archive
    with pytest.raises(InvalidParameterError, match="not a removal replay"):
        R.load_replay(tmp_path / "array.npy")
    np.savez(tmp_path / "v3.npz", **{**z, "version": np.array([1, 2])})
    with pytest.raises(InvalidParameterError, match="not a removal replay"):
        R.load_replay(tmp_path / "v3.npz")
    np.savez(tmp_path / "flat.npz", **{**z, "qpos": z["qpos"][:, 0]})
    with pytest.raises(InvalidParameterError, match="shapes"):
        R.load_replay(tmp_path / "flat.npz")
    empty = {k: (v[:0] if k in ("t", "qpos", "box", "grip", "zmp", "margin") else v) for k, v in z.items()}
    np.savez(tmp_path / "empty.npz", **empty)
    with pytest.raises(InvalidParameterError, match="shapes"):
        R.load_replay(tmp_path / "empty.npz")
    np.savez(tmp_path / "objects.npz", **{**z, "robot": np.array([{"a": 1}], dtype=object)})
    with pytest.raises(InvalidParameterError, match="not a removal replay"):
        R.load_replay(tmp_path / "objects.npz")
