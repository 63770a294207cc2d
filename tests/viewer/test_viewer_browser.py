"""The viewer in a real headless browser: Debian's Chromium driven by Playwright (no browser download).

.ci/run installs Chromium when it is missing and sets REACH_JAX_REQUIRE_BROWSER=1, so that in CI a missing
browser fails these tests instead of skipping them.
"""

import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from reach_jax.viewer import scene

CHROMIUM = os.environ.get("REACH_JAX_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]  # fmt: skip


def _need_browser():
    missing = []
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        missing.append("playwright")
    if CHROMIUM is None:
        missing.append("chromium (apt-get install chromium)")
    pytest.importorskip("viser")
    if missing:
        msg = "no browser for the viewer tests: " + ", ".join(missing)
        if os.environ.get("REACH_JAX_REQUIRE_BROWSER") == "1":
            pytest.fail(msg)
        pytest.skip(msg)


@pytest.fixture(scope="module")
def browser():
    _need_browser()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        yield b
        b.close()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _row_inputs(page, label: str):
    """The inputs of the GUI row labelled ``label`` (viser's label ``for`` does not always name its input)."""
    row = page.locator(f"xpath=//label[text()='{label}']/ancestor::div[contains(@class,'mantine-Flex-root')][1]")
    return row.locator("input")


def _status(page) -> str:
    return _row_inputs(page, "status").first.input_value()


def _wait_status(page, pred, timeout=60.0) -> str:
    end = time.time() + timeout
    while time.time() < end:
        s = _status(page)
        if pred(s):
            return s
        time.sleep(0.1)
    raise AssertionError(f"status never matched; last: {_status(page)!r}")


def _target_inputs(page, hand="right"):
    return _row_inputs(page, f"{hand} target (m)")


def _not_blank(png: bytes) -> float:
    import io

    import imageio.v3 as iio

    img = iio.imread(io.BytesIO(png))[..., :3].astype(float)
    return float(img.std())


def test_a_gui_edit_in_the_browser_moves_the_posture_and_shows_the_status(browser, tmp_path):
    from reach_jax.viewer.app import Viewer
    from reach_jax.viewer.query import PostureQuery

    q = PostureQuery()
    q.warm(("right",))
    v = Viewer(q, port=_free_port())
    try:
        assert v.wait_idle(60)
        page = browser.new_page(viewport={"width": 1200, "height": 800})
        page.goto(f"http://127.0.0.1:{v.port}/")
        page.wait_for_selector("canvas", timeout=60_000)
        first = _wait_status(page, lambda s: s.startswith(("CONVERGED", "BOUND_LIMITED")))
        bones0 = v.state()["bones"]
        shot = page.screenshot(path=str(tmp_path / "viewer.png"))
        assert _not_blank(shot) > 5.0  # a scene and a panel, not an empty page
        x, y, z = (_target_inputs(page).nth(i) for i in range(3))
        z.fill("-0.2")  # into the floor, typed in the GUI
        z.press("Enter")
        _wait_status(page, lambda s: s.startswith("BELOW_FLOOR"))
        assert v.wait_idle(60)
        standing = scene.skeleton_segments(q.standing({"right": (0, 0, 1)}, "X", "", 0.0).points)
        np.testing.assert_allclose(v.state()["bones"], standing, atol=1e-6)  # no stale posture
        z.fill("0.75")
        z.press("Enter")
        x.fill("0.45")
        x.press("Enter")
        last = _wait_status(page, lambda s: s.startswith(("CONVERGED", "BOUND_LIMITED")) and s != first)
        assert v.wait_idle(60)
        s = v.state()
        assert s["ok"] and s["status_text"] == last
        assert np.abs(s["bones"] - bones0).max() > 0.01  # the posture nodes moved
        out = os.environ.get("REACH_JAX_VIEWER_SCREENSHOT")  # docs/viewer.png is made this way
        page.screenshot(path=out or str(tmp_path / "viewer_moved.png"))
        page.close()
    finally:
        assert v.close(timeout=60)  # a loaded CI machine: let a helper finish its call


def test_reach_jax_view_serves_survives_a_closed_tab_and_stops_on_ctrl_c(browser, tmp_path):
    port = _free_port()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "reach_jax.cli", "view", "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)  # fmt: skip
    try:
        line = proc.stdout.readline()  # blocks until the query is compiled and the server is up
        assert line.startswith(f"reach-jax view: http://127.0.0.1:{port}"), line + proc.stderr.read()
        for _ in range(2):  # a closed tab does not stop the server: a second one connects
            page = browser.new_page()
            page.goto(f"http://127.0.0.1:{port}/")
            page.wait_for_selector("canvas", timeout=60_000)
            _wait_status(page, lambda s: s.startswith(("CONVERGED", "BOUND_LIMITED")))
            page.close()
        assert proc.poll() is None
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=60)
        err = proc.stderr.read()
        assert rc == 0, err
        assert "stopped" in err and "Traceback" not in err and "terminate called" not in err
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_view_reports_bad_arguments_before_starting():
    bad = [
        ["view", "--port", "70000"],
        ["view", "--workspace", "0"],
        ["view", "--robot", "nao"],
        ["view", "--play", "no-such-run.npz"],
        ["view", "--host", "192.0.2.1"],
        ["remove-obstacle", "--at", "0.3", "-0.1", "--replay", "no/dir/r.npz"],
    ]
    for args in bad:
        r = subprocess.run([sys.executable, "-m", "reach_jax.cli", *args], capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, (args, r.stderr)
        assert "error" in r.stderr and "Traceback" not in r.stderr
