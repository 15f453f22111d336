"""Make the README's viewer screenshots from a demo run (``make demo`` first).

Run: ``.venv/bin/python docs/screenshots.py [RUN_DIR]`` (default ``out``); writes
``docs/img/viewer_*.png``. Uses Debian's Chromium headless through Playwright, as the tests do.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

from gisslip.run import Run
from gisslip.viewer import Viewer

HERE = Path(__file__).resolve().parent
ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--disable-gpu",
        "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run"]


def main(run_dir: str = "out") -> None:
    from playwright.sync_api import sync_playwright

    run = Run.open(run_dir)
    viewer = Viewer(run.scene(), run=run, port=0, per_browser=False).start()  # one panel: the script drives it
    shots = HERE / "img"
    shots.mkdir(exist_ok=True)
    try:
        with tempfile.TemporaryDirectory() as profile, sync_playwright() as p:
            ctx = p.chromium.launch_persistent_context(profile, executable_path="/usr/bin/chromium", headless=True,
                                                       args=ARGS, viewport={"width": 1400, "height": 900})
            page = ctx.new_page()
            page.goto(viewer.url)
            page.wait_for_selector("canvas", timeout=60_000)
            time.sleep(12)
            # viser's notice that WebGL runs in software (true, headless) would cover the view
            for button in page.locator(".mantine-Notification-closeButton, button.mantine-CloseButton-root").all():
                button.click()
            time.sleep(2)
            page.screenshot(path=str(shots / "viewer_3d_ortho.png"))
            viewer.set_view("map")
            viewer.gui.drape.value = "slip_risk_worst: P(slip > limit)"
            time.sleep(6)
            page.screenshot(path=str(shots / "viewer_map_pexceed.png"))
            sand = run.scene()["drives"].data.query("kind == 'sand' and site == 'Hidden Valley 709'")
            c = sand.geometry.iloc[0].centroid
            viewer.handle_click(float(c.x), float(c.y))
            time.sleep(4)
            page.screenshot(path=str(shots / "viewer_map_pexceed_click.png"))
            viewer.set_view("3d")
            viewer.gui.drape.value = "slip_risk_worst: Expected slip"
            time.sleep(6)
            page.screenshot(path=str(shots / "viewer_3d_expected_slip.png"))
            ctx.close()
    finally:
        viewer.stop()
    print(f"screenshots in {shots}")


if __name__ == "__main__":
    main(*sys.argv[1:])
