"""The viser viewer in headless Chromium (Playwright, Debian's /usr/bin/chromium):
panels, bolt picking, gizmo drags, add/remove, proposals and the static page. Assertions
are on Python-side state; one screenshot is checked to be non-blank."""
from __future__ import annotations

import time

import numpy as np
import pytest

from compute.assessment import assess
from compute.orientation import axial_angle_deg
from viewer.app import ViewerApp
from viewer.design import DesignModel
from viewer.sample import OFFSET, sample_result

pytestmark = pytest.mark.browser
from browser_util import ARGS, CHROMIUM, SCENE_CANVAS, T, T_MS, H, W, click_button, open_tab, wait_text, wait_until  # noqa: F401




@pytest.fixture(scope="module")
def result():
    return sample_result(n_points=30_000, seed=1)


class Session:
    """A viewer app on a free port with one connected page."""

    def __init__(self, browser, result, **kw):
        self.model = DesignModel(result)
        self.app = ViewerApp(self.model, port=0, **kw)
        self.page = browser.new_page(viewport={"width": W, "height": H})
        self.errors = []
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.goto(f"http://127.0.0.1:{self.app.port}/")
        self.client = wait_until(lambda: next(iter(self.app.server.get_clients().values()), None), 30, "client")
        wait_until(lambda: self.page.evaluate(SCENE_CANVAS), 30, "a sized scene canvas")

    def local(self, p):
        return np.asarray(p, dtype=np.float64) + OFFSET - self.model.origin

    def look(self, position, look_at, up=(0.0, 0.0, 1.0)):
        """Set this client's camera and wait until the browser reports it back."""
        self.app.nav.apply(self.client, dict(position=position, look_at=look_at, up=up))
        wait_until(lambda: np.allclose(self.client.camera.position, position, atol=1e-3), T, "camera")
        self.frames(3)  # the new camera has been rendered (gizmo and bolt matrices follow it)

    def frames(self, n: int) -> None:
        """Wait for n animation frames of the page (slow under software WebGL on a busy machine)."""
        self.page.evaluate("n => new Promise(r => { const f = k => k ? requestAnimationFrame(() => f(k - 1)) : r(); f(n); })", n)
        time.sleep(0.1)

    def project(self, x) -> tuple[float, float]:
        """Pixel of scene point x for the current camera (vertical fov, pinhole)."""
        cam = self.client.camera
        p, la, up = (np.asarray(v, dtype=np.float64) for v in (cam.position, cam.look_at, cam.up_direction))
        f = (la - p) / np.linalg.norm(la - p)
        r = np.cross(f, up)
        r /= np.linalg.norm(r)
        u = np.cross(r, f)
        d = np.asarray(x, dtype=np.float64) - p
        k = (H / 2) / np.tan(cam.fov / 2)
        return W / 2 + k * d @ r / (d @ f), H / 2 - k * d @ u / (d @ f)

    def drag(self, a, b, steps=12):
        m = self.page.mouse
        m.move(*a)
        m.down()
        for i in range(1, steps + 1):
            m.move(a[0] + (b[0] - a[0]) * i / steps, a[1] + (b[1] - a[1]) * i / steps)
            time.sleep(0.03)
        m.up()

    def view_bolt_side(self, bid, dist=1.6):
        """Camera beside a bolt's exposed end, looking at it across the drive."""
        b = self.model.bolt(bid)
        target = self.model.to_scene(b.head) + np.asarray(b.axis) * 0.5 * b.exposed_length_m
        side = self.model.surface.drive_dir
        self.look(target - side * dist - np.asarray(b.axis) * 0.3, target)
        return target

    def close(self):
        self.page.close()
        self.app.stop()


@pytest.fixture()
def session(browser, result):
    s = Session(browser, result)
    yield s
    s.close()


def fresh(model):
    return assess(model.sets, model.planes, model.active(), model.config)


def test_page_loads_with_all_panels_and_renders(session):
    page = session.page
    for tab in ("View", "Sets", "Bolts", "Design", "Stereonet"):
        page.get_by_role("tab", name=tab).wait_for(timeout=T_MS)
    text = page.inner_text("body")
    for words in ("as-built", "proposal", "unsupported sets", "colour points by", "point size",
                  "colour bolts by", "plane opacity", "navigation"):
        assert words in text, words
    open_tab(page, "Sets")
    wait_text(page, "unsupported")
    wait_until(lambda: session.app.stereo.renders >= 1, 20, "stereonet image")
    assert session.app.stereo.error is None
    png = page.screenshot()
    from io import BytesIO

    from PIL import Image
    img = np.asarray(Image.open(BytesIO(png)).convert("L"))[:, : W * 2 // 3]  # scene, not the panel
    assert img.std() > 10 and len(np.unique(img)) > 30  # a rendered scene, not a blank canvas
    assert not session.errors


def test_clicking_a_bolt_selects_it(session, browser):
    # a second browser joins the same session (a review meeting): it sees the selection
    watcher = browser.new_page(viewport={"width": 800, "height": 600})
    try:
        watcher.goto(f"http://127.0.0.1:{session.app.port}/")
        wait_until(lambda: len(session.app.server.get_clients()) == 2, T, "second client")
        open_tab(watcher, "Design")
        wait_text(watcher, "click a bolt to select it")
        target = session.view_bolt_side(3)
        x, y = session.project(target)
        assert 0 < x < W * 0.6 and 0 < y < H
        session.page.mouse.click(x, y)
        wait_until(lambda: session.app.view.selected == 3, T, "selection of bolt 3")
        wait_until(lambda: "bolt 3" in session.app.gui.selection.content, T, "selection panel")  # set after .selected
        wait_text(watcher, "bolt 3 (asBuilt)")
    finally:
        watcher.close()
    assert session.app.view.gizmo is not None and session.app.view.gizmo.visible
    # the crossed planes of a selected bolt are highlighted
    session.app.select_bolt(0)
    assert session.model.bolt(0).crossed_plane_ids == [0]
    assert session.app.view.highlight is not None


def test_walk_mode_keyboard_keeps_eye_height(session):
    s, nav = session, session.app.nav
    s.app.gui.nav_mode.value = "walk"
    along = nav.presets()["along the drive"]
    s.look(along["position"], along["look_at"])
    p0 = np.asarray(s.client.camera.position, dtype=np.float64)
    s.page.mouse.move(W * 0.3, H * 0.5)
    d = nav.surface.drive_dir
    s.page.keyboard.down("w")  # viser's keyboard camera movement: W forward (2 m/s of frame time)
    try:
        wait_until(lambda: abs((np.asarray(s.client.camera.position) - p0) @ d) > 0.5, T, "walked along the drive")
    finally:
        s.page.keyboard.up("w")
    wait_until(lambda: abs(s.client.camera.position[2] - nav.eye_at(*s.client.camera.position[:2])) < 0.06,
               5, "eye height kept above the floor")


def _gizmo_frame(s, bid):
    g = s.app.view.gizmo
    from viewer.geometry import quat_from_z
    q = np.asarray(g.wxyz)
    w, x, y, z = q
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    return np.asarray(g.position), R, quat_from_z


def _settle(state, quiet_s: float = 0.6, timeout: float = T):
    """Wait until ``state()`` has not changed for ``quiet_s`` seconds."""
    t0, last, since = time.time(), state(), time.time()
    while time.time() - t0 < timeout:
        time.sleep(0.1)
        now = state()
        if now != last:
            last, since = now, time.time()
        elif time.time() - since >= quiet_s:
            return
    raise AssertionError("the model kept changing")


def test_gizmo_drag_moves_and_rotates_a_bolt(session):
    s, m = session, session.model
    s.app.select_bolt(2)  # back bolt at y = 7.5, crossing nothing
    assert m.bolt(2).crossed_plane_ids == [] and m.bolt(2).inside_cone_set_ids == [0]
    collar = m.to_scene(m.bolt(2).collar)
    # look at the gizmo from below and across the drive
    s.look(collar + np.array([-3.0, -1.0, -2.2]), collar)
    pos, R, _ = _gizmo_frame(s, 2)
    scale = 0.8
    # translation: drag the arrow of the gizmo's local y axis (along the drive) 5 m south
    a = s.project(pos + R[:, 1] * 0.8 * scale)
    b = s.project(pos + R[:, 1] * 0.8 * scale - R[:, 1] * 5.0)
    s.drag(a, b, steps=20)
    wait_until(lambda: np.linalg.norm(m.to_scene(m.bolt(2).collar) - collar) > 1.0, T, "bolt moved")
    _settle(lambda: (tuple(m.bolt(2).collar), tuple(m.bolt(2).crossed_plane_ids)))  # late drag events
    moved = m.bolt(2)
    assert moved.status == "proposed"
    assert m.surface.tree.query(m.to_scene(moved.collar))[0] < 0.02  # collar kept on the rock
    expect = fresh(m).per_bolt[2]
    assert moved.crossed_plane_ids == expect.crossed_plane_ids
    assert 0 in moved.crossed_plane_ids  # now under the bedding plane 0
    assert s.app.drag_ms  # every drag event was timed
    # rotation: try the gizmo's rings until the axis turns; the cone status must follow assess
    axis0 = np.asarray(m.bolt(2).axis)
    collar = m.to_scene(m.bolt(2).collar)
    s.look(collar + np.array([-3.0, -1.0, -2.2]), collar)
    turned = False
    for i, j in ((1, 2), (0, 2), (0, 1)):
        pos, R, _ = _gizmo_frame(s, 2)
        for r in (0.65, 0.5, 0.8):
            mid = pos + scale * r * (R[:, i] + R[:, j]) / np.sqrt(2)
            start = s.project(mid)
            tang = s.project(mid + scale * 0.6 * (R[:, j] - R[:, i]))
            s.drag(start, tang, steps=15)
            time.sleep(0.5)
            if axial_angle_deg(m.bolt(2).axis, axis0) > 15:
                turned = True
                break
        if turned:
            break
    assert turned, "no gizmo ring turned the bolt"
    _settle(lambda: (tuple(m.bolt(2).axis), tuple(m.bolt(2).inside_cone_set_ids)))
    b = m.bolt(2)
    expect = fresh(m).per_bolt[2]
    assert b.inside_cone_set_ids == expect.inside_cone_set_ids
    assert b.crossed_plane_ids == expect.crossed_plane_ids
    assert 0 not in b.inside_cone_set_ids  # tilted out of the bedding set's cone
    assert m.undo()  # one undo step per gesture
    assert axial_angle_deg(m.bolt(2).axis, axis0) < 1e-6


def test_add_and_remove_change_unsupported_sets(session):
    s, m, G = session, session.model, session.app.gui
    assert m.counts().unsupported_set_ids == [2]
    # add: arm "add at next rock click", orientation along set 2's pole, click the west wall
    G.add_mode.value = "set pole"
    G.add_set.value = "2"
    G.add_armed.value = True
    wall = s.local([-2.5, 4.0, 1.6])
    s.look(wall + np.array([3.0, 0.0, 0.1]), wall)
    s.page.mouse.click(*s.project(wall))
    # the layout changes before the re-assessment and the panels: wait for the panels
    wait_until(lambda: len(m.active()) == 7 and "unsupported" not in G.sets.content, T, "bolt added")
    new = [b for b in m.active() if b.status == "proposed"][0]
    assert axial_angle_deg(new.axis, m.sets[2].normal) < 1e-6
    assert m.counts().unsupported_set_ids == [] == fresh(m).assessment.unsupported_set_ids
    assert s.app.rock_info["plane_id"] >= -1 and "rock" in G.rock.content
    wait_until(lambda: f"added bolt {new.id}" in s.app.messages and s.app.view.selected == new.id, T,
               "the click handler finished (it selects the new bolt)")
    # remove the only bolt in set 1's cone through the Design tab's button
    s.app.select_bolt(5)
    open_tab(s.page, "Design")
    click_button(s.page, "remove")
    try:
        wait_until(lambda: m.bolt(5).status == "removed" and "unsupported" in G.sets.content, T, "bolt removed")
    except AssertionError:
        print("DEBUG", m.bolt(5).status, m.counts(), G.sets.content, s.app.messages)
        raise
    assert m.counts().unsupported_set_ids == [1] == fresh(m).assessment.unsupported_set_ids
    open_tab(s.page, "Sets")
    s.page.get_by_text("1 unsupported").wait_for(timeout=T_MS)  # the browser's sets panel shows it
    open_tab(s.page, "Design")
    click_button(s.page, "undo")
    wait_until(lambda: m.counts().unsupported_set_ids == [], T, "undo")


def test_save_and_reload_proposal_reproduces_assessment(browser, result, tmp_path):
    import usd_export

    usd_export.write_stage(result, tmp_path / "scene.usdc")
    from viewer.loader import load_result
    base = load_result(tmp_path / "scene.usdc")
    s = Session.__new__(Session)
    s.model = DesignModel(base)
    s.app = ViewerApp(s.model, port=0, base_stage=tmp_path / "scene.usdc", stereonet=False)
    try:
        m = s.model
        m.move_bolt(1, m.to_scene(m.bolt(1).collar) + [0.0, -3.0, 0.0])
        m.add_bolt(m.to_scene(OFFSET + [-2.5, 4.0, 1.5]), "pole", set_id=2)
        m.remove_bolt(5)
        page = browser.new_page(viewport={"width": W, "height": H})
        page.goto(f"http://127.0.0.1:{s.app.port}/")
        wait_until(lambda: s.app.server.get_clients(), 30, "client")
        open_tab(page, "Design")
        s.app.gui.save_path.value = str(tmp_path / "proposal.usda")  # the shared text box
        click_button(page, "save proposal")
        wait_until(lambda: (tmp_path / "proposal.csv").is_file() and (tmp_path / "proposal.usda").is_file(),
                   15, "proposal written")
        page.close()
        before = m.assessment
    finally:
        s.app.stop()
    stage_bytes = (tmp_path / "scene.usdc").read_bytes()
    # reload through the CLI path: --proposal LAYER
    import argparse

    from viewer import cli
    p = argparse.ArgumentParser()
    cli.configure(p)
    model, info = cli.build(p.parse_args([str(tmp_path), "--proposal", str(tmp_path / "proposal.usda")]))
    app = ViewerApp(model, port=0, base_stage=info["base_stage"], stereonet=False)
    try:
        app.load_proposal(tmp_path / "proposal.usda")
        after = model.assessment
        assert after.unsupported_set_ids == before.unsupported_set_ids
        assert after.bolts_outside_all_cones == before.bolts_outside_all_cones
        assert after.per_set_bolt_count == before.per_set_bolt_count
        assert sorted((c.bolt_id, c.plane_id) for c in after.crossings) == \
            sorted((c.bolt_id, c.plane_id) for c in before.crossings)
        assert model.bolt(5).status == "removed"
    finally:
        app.stop()
    assert (tmp_path / "scene.usdc").read_bytes() == stage_bytes  # as-built stage untouched


def test_static_html_opens_from_file(browser, result, tmp_path):
    from viewer.export import export_html

    out = tmp_path / "share.html"
    n = export_html(DesignModel(result), out, max_points=20_000)
    assert out.is_file() and n > 100_000
    page = browser.new_page(viewport={"width": 900, "height": 600})
    errors = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(out.as_uri())
    wait_until(lambda: page.evaluate(SCENE_CANVAS), 30, "a sized scene canvas")
    time.sleep(3)
    from io import BytesIO

    from PIL import Image
    img = np.asarray(Image.open(BytesIO(page.screenshot())).convert("L"))
    assert img.std() > 10  # the scene rendered from the embedded data
    assert not errors
    page.close()
