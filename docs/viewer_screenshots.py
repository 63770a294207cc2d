"""The README's pictures of ``reach-jax view``: docs/viewer.png (DRC-Hubo), docs/viewer_workspace.png (its
workspace coloured by manipulability) and docs/viewer_g1.png (G1).

    python docs/viewer_screenshots.py [--chromium /usr/bin/chromium] [--replay run.npz]

``--replay``: a G1 removal of ``reach-jax remove-obstacle --robot g1 --at 0.30 -0.15 --mass 3 --replay run.npz``,
drawn at the lift as docs/viewer_g1_replay.png.

Starts the viewer in this process, drives Debian's Chromium headless through Playwright (as
tests/viewer/test_viewer_browser.py does), moves the target, and saves what the browser shows.
"""

from __future__ import annotations

import argparse
import pathlib
import time

import numpy as np

DOCS = pathlib.Path(__file__).resolve().parent
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]  # fmt: skip


def shot(browser, robot: str, path: pathlib.Path, workspace: bool, replay=None) -> None:
    from reach_jax.viewer.app import Viewer
    from reach_jax.viewer.query import PostureQuery

    q = PostureQuery(robot)
    q.warm(("right",))
    v = Viewer(q, port=0, workspace_n=4096, replay=replay)
    try:
        v.set_target("right", q.default_target("right") + [0.05 * q.reach(), -0.1 * q.reach(), 0.1 * q.reach()])
        v.wait_idle(120)
        if workspace:
            v.gui_ws.value = True
            v.gui_ws_by.value = "mm"
            v.wait_idle(120)
            time.sleep(1)
            while v.gui_ws_text.value.startswith("solving"):
                time.sleep(0.5)
        page = browser.new_page(viewport={"width": 1200, "height": 760})
        page.goto(f"http://127.0.0.1:{v.port}/")
        page.wait_for_selector("canvas", timeout=120_000)
        if replay is not None:  # the Balance tab at the lift: the box in the hand, the ZMP trail on the soles
            page.get_by_text("Balance", exact=True).click()
            v.gui_time.value = round(float(replay.t[int(np.argmax(replay.box[:, 2]))]), 2)
            v.draw_frame()
        time.sleep(4)
        for button in page.locator(".mantine-Notification-closeButton").all():  # "software WebGL" notice
            button.click()
        time.sleep(1)
        page.screenshot(path=str(path))
        page.close()
        print(f"wrote {path.name}: {v.state()['status_text']}")
    finally:
        v.close()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--chromium", default="/usr/bin/chromium")
    p.add_argument("--replay", type=pathlib.Path, help="a G1 removal replay: also docs/viewer_g1_replay.png")
    args = p.parse_args()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=args.chromium, args=FLAGS)
        shot(b, "drc-hubo", DOCS / "viewer.png", workspace=False)
        shot(b, "drc-hubo", DOCS / "viewer_workspace.png", workspace=True)
        shot(b, "g1", DOCS / "viewer_g1.png", workspace=False)
        if args.replay is not None:
            from reach_jax.humanoid.replay import load_replay

            shot(b, "g1", DOCS / "viewer_g1_replay.png", workspace=False, replay=load_replay(args.replay))
        b.close()


if __name__ == "__main__":
    main()
