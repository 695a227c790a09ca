"""Screenshots of the viewer and the XR page for docs/img (headless Debian Chromium).

    python -m viewer.shots RESULT_DIR OUT_DIR [--gt-bolts gt.json]

``--gt-bolts`` swaps the result's bolts for a simulator's ground-truth bolts (while no
trained bolt segmenter exists, the geometric baseline's bolts are too noisy to show the
what-if design). Writes viewer_overview.png, viewer_selected.png, viewer_proposal.png and
xr_page.png, and prints what each shows.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

CHROMIUM = "/usr/bin/chromium"
ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
        "--disable-sync", "--no-first-run"]
SCENE_CANVAS = "Array.from(document.querySelectorAll('canvas')).some(c => c.width > 0 && c.height > 0)"


def gt_bolts(gt_path: Path) -> list:
    """Ground-truth bolts of a simulated scan as ``compute.model.Bolt`` (input frame)."""
    from .geometry import make_bolt

    gt = json.loads(Path(gt_path).read_text())
    return [make_bolt(b["id"], b["collar"], b["axis"], b["exposed_length_m"], length_m=b.get("length_m"),
                      surface_normal=b.get("surface_normal"), status="asBuilt") for b in gt["bolts"]]


def _wait(cond, timeout=30.0):
    t = time.time()
    while time.time() - t < timeout:
        if cond():
            return True
        time.sleep(0.1)
    raise TimeoutError("condition not met")


def _quiet(page) -> None:
    """Hide viser's 'software WebGL' notice (headless Chromium renders with SwiftShader)."""
    page.evaluate("""() => { for (const el of document.querySelectorAll('div')) {
        if (el.childElementCount < 8 && /Software WebGL rendering detected/.test(el.textContent)
            && el.getBoundingClientRect().width < 400) { el.style.display = 'none'; } } }""")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("result")
    ap.add_argument("out")
    ap.add_argument("--gt-bolts", help="gt.json of the simulated scan")
    ap.add_argument("--width", type=int, default=1400)
    ap.add_argument("--height", type=int, default=860)
    ap.add_argument("--max-points", type=int, default=150_000,
                    help="LOD budget (software WebGL in headless Chromium is slow)")
    a = ap.parse_args(argv)

    import dataclasses

    from playwright.sync_api import sync_playwright

    from .app import ViewerApp
    from .design import DesignModel
    from .loader import load_result
    from .xr.server import XRServer

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    result = load_result(a.result)
    if a.gt_bolts:
        result = dataclasses.replace(result, bolts=gt_bolts(Path(a.gt_bolts)))
    model = DesignModel(result)
    app = ViewerApp(model, port=0, max_points=a.max_points)
    xr = XRServer(model, app, port=0, folder=Path(a.result))
    W, H = a.width, a.height
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
            page = browser.new_page(viewport={"width": W, "height": H})
            page.set_default_timeout(120_000)
            page.goto(f"http://127.0.0.1:{app.port}/")
            _wait(lambda: app.server.get_clients())
            _wait(lambda: page.evaluate(SCENE_CANVAS))
            client = next(iter(app.server.get_clients().values()))
            _wait(lambda: app.stereo.renders >= 1)
            time.sleep(2)
            _quiet(page)
            app.nav.apply(client, app.nav.presets()["reset"])
            time.sleep(2.5)
            page.screenshot(path=str(out / "viewer_overview.png"))
            print("overview:", model.counts())

            # a bolt selected: the one that crosses the most planes, seen from beside it
            bolts = sorted(model.active(), key=lambda b: (-len(b.crossed_plane_ids), b.id))
            sel = bolts[0]
            app.select_bolt(sel.id)
            app.gui.point_size.value = 0.012  # close up: smaller points, the bar shows
            app.nav.apply(client, app.nav.bolt_pose(sel.id, offset_m=3.5))
            page.get_by_role("tab", name="Design").click()
            time.sleep(2.5)
            page.screenshot(path=str(out / "viewer_selected.png"))
            print(f"selected: bolt {sel.id}, crosses {sel.crossed_plane_ids}, cones {sel.inside_cone_set_ids}")

            # a proposal: turn out-of-cone bolts onto the pole of an unsupported / least-held
            # set (into a cone) and remove one in-cone bolt, so that cone status changes
            c0 = model.counts()
            held = sorted(model.sets, key=lambda s: (c0.per_set_bolt_count.get(str(s.id), 0), s.id))
            changed = []
            for b in [x for x in model.active() if not x.inside_cone_set_ids][:3]:
                s = held[len(changed) % len(held)]
                collar = model.to_scene(b.collar)
                axis = model.axis_for(collar, "pole", s.id)
                model.move_bolt(b.id, collar, axis)
                changed.append((b.id, s.id, model.bolt(b.id).inside_cone_set_ids))
            b = changed[0][0]
            app.select_bolt(b)
            app.nav.apply(client, app.nav.bolt_pose(b, offset_m=3.5))
            page.get_by_role("tab", name="Bolts").click()
            time.sleep(3)
            page.screenshot(path=str(out / "viewer_proposal.png"))
            print("proposal: turned", changed, "as-built", model.counts("asBuilt"), "proposal", model.counts())

            xp = browser.new_page(viewport={"width": 1000, "height": 640})
            xp.goto(f"http://127.0.0.1:{xr.port}/")
            xp.wait_for_function("window.__xr && window.__xr.ready && window.__xr.state", timeout=60_000)
            time.sleep(2)
            xp.screenshot(path=str(out / "xr_page.png"))
            print("xr page: frames", xp.evaluate("__xr.frames"))
            browser.close()
    finally:
        xr.stop()
        app.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
