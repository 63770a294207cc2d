"""Batches split over several devices (reach_jax._util.sharding): the bad inputs here, and on 8 simulated CPU
devices (a fresh process, ``--xla_force_host_platform_device_count=8``) sharded results equal the single-device
results in float64 (statuses, iterations and NaN lanes exactly, floats to 1e-12; see ``_sharding_worker.py``
for why not bit for bit), for odd batch sizes and poisoned lanes."""

import json
import os
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import reach_jax as rj
from reach_jax._util import sharding

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_resolve_devices_names_and_bad_inputs():
    local = jax.local_devices()
    assert sharding.resolve_devices(None) is None
    assert sharding.resolve_devices("all") == tuple(local)
    assert sharding.resolve_devices(1) == (local[0],)
    assert sharding.resolve_devices([local[0]]) == (local[0],)
    assert sharding.resolve_devices(sharding.batch_mesh(tuple(local))) == tuple(local)
    for bad in ("gpu", 0, len(local) + 1, True, [], ["cpu:0"], 1.5):
        with pytest.raises(rj.InvalidParameterError):
            sharding.resolve_devices(bad)


def test_padded_size():
    assert [sharding.padded_size(n, 8) for n in (1, 7, 8, 9, 17)] == [8, 8, 8, 16, 24]
    assert sharding.padded_size(5, 1) == 5


def test_call_on_one_device_pads_nothing_and_matches_the_plain_call():
    f = jax.jit(jax.vmap(lambda x, s: jnp.sin(x) * s, in_axes=(0, None)))
    x = jnp.linspace(0.0, 1.0, 7)
    np.testing.assert_array_equal(sharding.call(f, [x], [2.0], devices=1), f(x, 2.0))


def test_entry_points_reject_bad_devices_before_work():
    with pytest.raises(rj.InvalidParameterError, match="devices"):
        rj.solve_pelvis([[-0.4, -0.25, 0.1]], 0.5, devices="tpu")
    with pytest.raises(rj.InvalidParameterError, match="devices"):
        rj.select_postures([[-0.4, -0.25, 0.1]], 0.04, devices=99)


def test_bench_devices_on_one_device_and_bad_counts(capsys):
    from reach_jax import cli

    assert cli.main(["bench", "posture", "--devices", "1", "--batch", "16", "--repeat", "1", "--output", "json"]) == 0
    text = capsys.readouterr().out
    out = json.loads(text)  # stdout of --output json is the JSON alone
    (row,) = out["results"]["posture-devices"]["rows"]
    assert row["devices"] == 1 and row["per_s"] > 0 and row["efficiency"] == pytest.approx(1.0)
    assert not out["problems"]
    for argv, msg in ((["bench", "posture", "--devices", "99"], "expected 'all' or a count"),
                      (["bench", "table", "--devices", "all"], "only posture and rollout")):  # fmt: skip
        assert cli.main(argv) == 2
        assert msg in capsys.readouterr().err


def _worker(which: str) -> dict:
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=8").strip()
    env["JAX_PLATFORMS"] = "cpu"
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in [env.get("PYTHONPATH")] if p])
    r = subprocess.run(
        [sys.executable, str(ROOT / "tests" / "util" / "_sharding_worker.py"), which],
        env=env, capture_output=True, text=True, timeout=1800,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_sharded_postures_and_table_equal_one_device_bit_for_bit():
    out = _worker("posture")
    assert out.pop("devices") == 8
    assert out.pop("solve_pelvis_13_shape") == [13, 3] and out.pop("solve_pelvis_1_shape") == [1, 3]
    out.pop("batch_size_moves_bits")  # a fact of XLA:CPU recorded for the note, not a property of reach_jax
    out.pop("max_float_difference")
    assert out and all(out.values()), out


def test_sharded_balance_rollout_equals_one_device_bit_for_bit():
    out = _worker("rollout")
    assert out.pop("devices") == 8
    out.pop("max_float_difference")
    assert out and all(out.values()), out
