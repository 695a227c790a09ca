"""The WebXR page in headless Chromium with iwer emulating a headset: it enters an
immersive-vr session, renders XR frames, and a scripted controller select-and-move on a
bolt goes over our websocket to the viewer process, which re-assesses and updates a
connected viser client. Assertions on Python-side state (and the viser page's DOM)."""
from __future__ import annotations

import time

import numpy as np
import pytest

from compute.assessment import assess
from viewer.app import ViewerApp
from viewer.design import DesignModel
from viewer.sample import sample_result

pytestmark = pytest.mark.browser
from browser_util import ARGS, CHROMIUM, SCENE_CANVAS, T, T_MS, H, W, open_tab, wait_text, wait_until  # noqa: F401




def aim_quaternion(d) -> list[float]:
    """(x, y, z, w) turning a controller's -Z onto direction d (three.js world, Y up)."""
    d = np.asarray(d, float) / np.linalg.norm(d)
    a = np.array([0.0, 0.0, -1.0])
    v, c = np.cross(a, d), float(a @ d)
    if c < -0.999999:
        return [0.0, 1.0, 0.0, 0.0]
    q = np.r_[v, 1.0 + c]
    return (q / np.linalg.norm(q)).tolist()


def test_xr_session_select_and_move_updates_viser_client(browser):
    from viewer.xr.server import NODE, XRServer
    if not (NODE / "iwer" / "build" / "iwer.module.js").is_file():
        pytest.skip("viewer/xr/node_modules not installed (make setup runs npm ci)")
    model = DesignModel(sample_result(n_points=30_000, seed=1))
    app = ViewerApp(model, port=0, stereonet=False)
    xr = XRServer(model, app, port=0)
    viser_page = browser.new_page(viewport={"width": 1000, "height": 700})
    page = browser.new_page(viewport={"width": 900, "height": 600})
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    try:
        viser_page.goto(f"http://127.0.0.1:{app.port}/")
        wait_until(lambda: app.server.get_clients(), 30, "viser client")
        open_tab(viser_page, "Design")
        wait_text(viser_page, "click a bolt to select it")

        # desktop Chromium without a headset: a normal 3-D view, no "Enter VR"
        page.goto(f"http://127.0.0.1:{xr.port}/")
        page.wait_for_function("window.__xr && window.__xr.ready && window.__xr.frames > 2", timeout=30_000)
        assert not page.evaluate("navigator.xr && window.__iwerDevice")  # nothing emulated here
        assert not page.is_visible("#enter-vr")
        page.goto(f"http://127.0.0.1:{xr.port}/?emulate")
        page.wait_for_function("window.__xr && window.__xr.ready && window.__xr.state", timeout=30_000)
        assert page.is_visible("#enter-vr")  # iwer's navigator.xr supports immersive-vr
        page.click("#enter-vr")
        page.wait_for_function("window.__xr.session && window.__xr.xrFrames > 10", timeout=30_000)
        assert page.evaluate("window.__iwerDevice.activeSession !== undefined")

        bid = 2  # back bolt at y = 7.5 that crosses no plane
        before = model.bolt(bid)
        assert before.crossed_plane_ids == [] and len(xr.clients) == 1
        bw = page.evaluate(f"__xr.boltWorld({bid})")
        head, tip = np.asarray(bw["head"]), np.asarray(bw["tip"])
        target = head + (tip - head) / np.linalg.norm(tip - head) * 0.5 * before.exposed_length_m
        hand = np.array([0.2, 1.4, -0.3])

        def pose(direction):
            page.evaluate("([p, q]) => { const d = window.__iwerDevice; for (const h of ['left', 'right']) {"
                          " d.controllers[h].position.set(...p); d.controllers[h].quaternion.set(...q); } }",
                          [hand.tolist(), aim_quaternion(direction)])
            n = page.evaluate("__xr.xrFrames")
            page.wait_for_function(f"__xr.xrFrames > {n + 2}", timeout=T_MS)

        pose(target - hand)
        assert bid in (page.evaluate("__xr.rayHit(0)"), page.evaluate("__xr.rayHit(1)"))
        dist = np.linalg.norm(target - hand)
        page.evaluate("window.__iwerDevice.controllers.right.updateButtonValue('trigger', 1)")
        wait_until(lambda: app.view.selected == bid and xr.moves >= 1, T, "select + grab reached the viewer")
        # sweep the ray so the grabbed point travels 5 m south (three.js +Z) along the back
        goal = target + np.array([0.0, 0.0, 5.0])
        for k in range(1, 11):
            p = target + (goal - target) * k / 10
            pose(hand + (p - hand) / np.linalg.norm(p - hand) * dist - hand)
            time.sleep(0.06)
        page.evaluate("window.__iwerDevice.controllers.right.updateButtonValue('trigger', 0)")
        wait_until(lambda: xr.gestures == 1, T, "end of the grab")
        assert xr.moves >= 4  # start, several updates, end

        moved = model.bolt(bid)
        assert moved.status == "proposed"
        c0, c1 = model.to_scene(before.collar), model.to_scene(moved.collar)
        assert c0[1] - c1[1] > 2.0  # travelled south along the drive
        assert model.surface.tree.query(c1)[0] < 0.02  # collar kept on the rock
        expect = assess(model.sets, model.planes, model.active(), model.config)
        assert moved.crossed_plane_ids == expect.per_bolt[bid].crossed_plane_ids
        assert 0 in moved.crossed_plane_ids  # now under the bedding plane 0
        assert moved.inside_cone_set_ids == expect.per_bolt[bid].inside_cone_set_ids
        assert model.assessment.per_set_crossing_count == expect.assessment.per_set_crossing_count
        assert model.undo() and np.allclose(model.bolt(bid).collar, before.collar)  # one gesture, one step
        assert model.redo()

        # the viser side: the app's batched bolt mesh and the connected browser's panel follow
        k = app.view.instance_ids.index(bid)
        assert np.allclose(app.view.bolts.batched_positions[k], model.to_scene(moved.head), atol=1e-4)
        wait_text(viser_page, f"bolt {bid} (proposed)")
        collar_txt = f"collar {moved.collar[0]:.2f}, {moved.collar[1]:.2f}"
        wait_text(viser_page, collar_txt)
        # and the headset page got the re-assessed state back
        page.wait_for_function(f"__xr.state.moves === {xr.moves}", timeout=T_MS)
        xb = page.evaluate(f"__xr.state.bolts.find(b => b.id === {bid})")
        assert xb["crossed"] == moved.crossed_plane_ids and xb["status"] == "proposed"
        assert np.allclose(xb["head"], model.to_scene(moved.head), atol=1e-3)
        assert page.evaluate("__xr.xrFrames") > 30 and not errors and not page.evaluate("__xr.errors.length")
    finally:
        page.close()
        viser_page.close()
        xr.stop()
        app.stop()
