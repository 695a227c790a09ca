"""The viser viewer: binds a :class:`DesignModel` to a viser server (scene + panels).

Every browser that opens the URL joins the same session: the scene, the panels and the
selection are shared (one person drives, the others watch or take over), while each
browser keeps its own camera. All edits go through the model, whose listeners redraw.
"""
from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from compute.errors import InputError

from . import colors, tables
from .design import DesignModel
from .navigation import Minimap, Navigator
from .scene import BOLT_COLOURINGS, BOLT_SCALARS, POINT_COLOURINGS, SceneView
from .stereo import StereonetWorker

ADD_MODES = {"surface normal": "normal", "set pole": "pole", "trend/plunge": "trend_plunge"}


class ViewerApp:
    def __init__(self, model: DesignModel, *, host: str = "127.0.0.1", port: int = 8080,
                 max_points: int = 1_000_000, voxel_m: float = 0.0, base_stage: Path | None = None,
                 proposal_path: Path | None = None, gui: bool = True, stereonet: bool = True):
        import viser

        self.model = model
        self.base_stage = base_stage
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.port = self.server.get_port()
        self.view = SceneView(self.server, model, max_points=max_points, voxel_m=voxel_m)
        self.nav = Navigator(model)
        self.view.bolt_click_cb = self._on_bolt_click
        self.view.gizmo_cb = self._on_gizmo
        self._last_bolt_click = 0.0
        self.rock_info: dict | None = None
        self.pick_marker = None
        self.cameras: dict[int, tuple] = {}
        self._minimap_t = 0.0
        self.update_ms: list[float] = []  # model change -> scene and panels queued (ms)
        self.drag_ms: list[float] = []  # gizmo event received -> everything queued (ms)
        self.messages: list[str] = []
        self.proposal_path = proposal_path
        reset = self.nav.presets()["reset"]
        self.server.initial_camera.position = tuple(reset["position"])
        self.server.initial_camera.look_at = tuple(reset["look_at"])
        self.stereo = None
        self.gui = None
        if gui:
            self._build_gui()
            if stereonet:
                self.stereo = StereonetWorker(model, self._show_stereonet)
                self.stereo.request()
        self.server.scene.on_click()(self._on_scene_click)
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_disconnect)
        model.listeners.append(self._on_model_change)

    # ---- GUI -------------------------------------------------------------------------
    def _build_gui(self) -> None:
        g = self.server.gui
        m = self.model
        self.gui = G = type("Gui", (), {})()
        g.configure_theme(control_width="large")
        G.summary = g.add_html(tables.summary_html(m))
        tabs = g.add_tab_group()
        with tabs.add_tab("View"):
            G.point_col = g.add_dropdown("colour points by", POINT_COLOURINGS, initial_value="set")
            G.point_size = g.add_slider("point size (m)", 0.005, 0.15, 0.005, self.view.point_size)
            G.bolt_col = g.add_dropdown("colour bolts by", BOLT_COLOURINGS, initial_value="cone status")
            G.legend = g.add_html(self._legend_html())
            G.opacity = g.add_slider("plane opacity", 0.0, 1.0, 0.05, self.view.plane_opacity)
            G.set_toggles = {}
            with g.add_folder("joint sets"):
                for s in m.sets:
                    G.set_toggles[s.id] = g.add_checkbox(f"set {s.id} {s.dip_deg:.0f}/{s.dip_direction_deg:03.0f}", True)
            G.bolt_labels = g.add_checkbox("bolt labels", False)
            G.plane_labels = g.add_checkbox("plane labels", False)
            with g.add_folder("navigation"):
                G.nav_mode = g.add_dropdown("mode", ("orbit", "walk", "fly"), initial_value="orbit")
                g.add_html("<div style='font-size:0.75em'>mouse: drag to look/orbit, wheel to dolly; keys: "
                           "W/S forward/back, A/D sideways, Q/E down/up, arrows turn. Walk keeps the eye "
                           f"{self.nav.eye:.1f} m above the floor; the buttons step by the slider's distance.</div>")
                G.speed = g.add_slider("step (m)", 0.1, 5.0, 0.1, 1.0)
                G.steps = g.add_button_group("move", ("◀ turn", "▲ forward", "▼ back", "turn ▶"))
                G.presets = g.add_button_group("view", ("look up at the back", "along the drive", "reset"))
                G.goto_kind = g.add_dropdown("go to", ("bolt", "plane"), initial_value="bolt")
                G.goto_id = g.add_number("id", 0, step=1)
                G.goto = g.add_button("go")
                self.map = Minimap(self.view.cloud_xyz)
                G.minimap = g.add_image(self.map.render(m, []), label="plan view")
        with tabs.add_tab("Sets"):
            G.sets = g.add_html(tables.sets_html(m))
        with tabs.add_tab("Bolts"):
            G.sort = g.add_dropdown("sort by", tuple(tables.BOLT_SORT_KEYS), initial_value="id")
            G.desc = g.add_checkbox("descending", False)
            G.bolts = g.add_html(tables.bolts_html(m))
        with tabs.add_tab("Design"):
            G.selection = g.add_html(tables.selection_html(m, None))
            G.select_id = g.add_number("select bolt", 0, step=1)
            G.select = g.add_button("select")
            G.snap = g.add_checkbox("keep collar on rock", True)
            G.length = g.add_number("bolt length (m)", m.config.bolt_length_m, min=0.3, max=20.0, step=0.1)
            G.set_length = g.add_button("set length")
            G.edit = g.add_button_group("edit", ("remove", "undo", "redo"))
            with g.add_folder("add a bolt"):
                G.add_mode = g.add_dropdown("orientation", tuple(ADD_MODES), initial_value="surface normal")
                G.add_set = g.add_dropdown("set", tuple(str(s.id) for s in m.sets) or ("-",))
                G.trend = g.add_number("trend (°)", 0.0, min=0.0, max=360.0, step=1.0)
                G.plunge = g.add_number("plunge (°)", 90.0, min=-90.0, max=90.0, step=1.0)
                G.add_armed = g.add_checkbox("add at next rock click", False)
            G.rock = g.add_html(tables.rock_html(None))
            G.save_path = g.add_text("proposal layer", str(self.proposal_path or "proposal.usda"))
            G.save = g.add_button("save proposal")
            G.status = g.add_html("")
        with tabs.add_tab("Stereonet"):
            G.stereonet = g.add_image(np.full((40, 40, 3), 255, np.uint8), label="stereonet")

        G.point_col.on_update(lambda _: self.view.set_point_colouring(G.point_col.value))
        G.point_size.on_update(lambda _: self.view.set_point_size(G.point_size.value))
        G.bolt_col.on_update(lambda _: self._set_bolt_colouring(G.bolt_col.value))
        G.opacity.on_update(lambda _: self.view.set_plane_opacity(G.opacity.value))
        for sid, cb in G.set_toggles.items():
            cb.on_update(lambda _, sid=sid, cb=cb: self.view.set_visible(sid, cb.value))
        G.bolt_labels.on_update(lambda _: self.view.set_labels("bolts", G.bolt_labels.value))
        G.plane_labels.on_update(lambda _: self.view.set_labels("planes", G.plane_labels.value))
        G.steps.on_click(self._on_step)
        G.presets.on_click(lambda e: self.nav.apply(e.client, self.nav.presets()[G.presets.value]))
        G.goto.on_click(self._on_goto)
        G.sort.on_update(lambda _: self._refresh_panels())
        G.desc.on_update(lambda _: self._refresh_panels())
        G.select.on_click(lambda _: self._guarded(self.select_bolt, int(G.select_id.value)))
        G.set_length.on_click(lambda _: self._guarded(self._set_length))
        G.edit.on_click(lambda e: self._guarded(self._on_edit, G.edit.value))
        G.save.on_click(lambda _: self._guarded(self.save_proposal, G.save_path.value))

    def _legend_html(self) -> str:
        mode = self.view.bolt_colouring
        if mode == "cone status":
            sw = [(colors.STATUS_COLOURS["inside"], "inside a set cone"),
                  (colors.STATUS_COLOURS["outside"], "outside all cones"),
                  (colors.STATUS_COLOURS["short"], "short protrusion"), (colors.SELECTED, "selected")]
            return "<div style='font-size:0.8em'>" + "".join(
                f"<span style='color:{colors.hex_colour(c)};-webkit-text-stroke:0.5px #555'>&#9632;</span> {t}&nbsp; " for c, t in sw) + "</div>"
        (lo, hi), unit, k = BOLT_SCALARS[mode][1:]
        lo, hi = f"{lo * k:g}", f"{hi * k:g}"
        return (f"<div style='font-size:0.8em'>{mode}<div style='height:10px;background:{colors.gradient_css()}'></div>"
                f"<span>{lo} {unit}</span><span style='float:right'>{hi} {unit}</span></div>")

    def _set_bolt_colouring(self, mode: str) -> None:
        self.view.bolt_colouring = mode
        self.view.refresh_bolts()
        if self.gui:
            self.gui.legend.content = self._legend_html()

    def _status(self, text: str) -> None:
        self.messages.append(text)
        if self.gui:
            self.gui.status.content = f"<div style='font-size:0.8em'>{text}</div>"

    def _guarded(self, fn, *args):
        """Run a GUI action; bad input becomes a status line, not a traceback."""
        try:
            return fn(*args)
        except (InputError, KeyError) as e:
            self._status(f"⚠ {e}")
            return None

    def _refresh_panels(self) -> None:
        if not self.gui:
            return
        G, m = self.gui, self.model
        with self.server.atomic():
            G.summary.content = tables.summary_html(m)
            G.sets.content = tables.sets_html(m)
            G.bolts.content = tables.bolts_html(m, G.sort.value, G.desc.value, self.view.selected)
            G.selection.content = tables.selection_html(m, self.view.selected)

    def _show_stereonet(self, img: np.ndarray) -> None:
        if self.gui:
            self.gui.stereonet.image = img

    # ---- model -> views --------------------------------------------------------------
    def _on_model_change(self, what: str) -> None:
        t = time.perf_counter()
        if self.view.selected is not None:
            try:
                if self.model.bolt(self.view.selected).status == "removed":
                    self.view.selected = None
            except KeyError:
                self.view.selected = None
        self.view.refresh_bolts()
        self._refresh_panels()
        self._refresh_minimap(force=True)
        if self.stereo:
            self.stereo.request()
        self.update_ms.append((time.perf_counter() - t) * 1e3)

    def _refresh_minimap(self, force: bool = False) -> None:
        if not self.gui or (not force and time.time() - self._minimap_t < 0.5):
            return
        self._minimap_t = time.time()
        self.gui.minimap.image = self.map.render(self.model, list(self.cameras.values()), self.view.selected)

    # ---- selection and picking -------------------------------------------------------
    def select_bolt(self, bolt_id: int | None) -> None:
        if bolt_id is not None:
            b = self.model.bolt(bolt_id)  # KeyError for unknown ids
            if b.status == "removed":
                raise InputError(f"bolt {bolt_id} is removed")
        self.view.select(bolt_id)
        if self.gui:
            if bolt_id is not None:
                self.gui.select_id.value = bolt_id
                self.gui.length.value = round(self.model.length(self.model.bolt(bolt_id)), 3)
            self._refresh_panels()
        self._refresh_minimap(force=True)

    def _on_bolt_click(self, bolt_id: int, event) -> None:
        self._last_bolt_click = time.time()
        self.select_bolt(bolt_id)

    def _on_scene_click(self, event) -> None:
        if time.time() - self._last_bolt_click < 0.4:
            return  # the same click already selected a bolt
        hit = self.model.surface.pick(event.ray_origin, event.ray_direction)
        if hit is None:
            return
        self._guarded(self.rock_click, hit)

    def rock_click(self, point_scene) -> dict:
        """Inspect the rock at a picked point, or add a bolt there when armed."""
        m = self.model
        info = m.surface.orientation(point_scene)
        info.update(m.surface.labels_at(point_scene))
        info["point"] = m.to_input(point_scene).tolist()
        self.rock_info = info
        if self.pick_marker is not None:
            self.pick_marker.remove()
        self.pick_marker = self.server.scene.add_icosphere("/pick", radius=0.06, color=(0, 255, 255),
                                                           position=tuple(point_scene))
        if self.gui:
            self.gui.rock.content = tables.rock_html(info)
            if self.gui.add_armed.value:
                self.gui.add_armed.value = False
                self.add_bolt_at(point_scene)
        return info

    def add_bolt_at(self, point_scene):
        G = self.gui
        mode = ADD_MODES[G.add_mode.value]
        set_id = int(G.add_set.value) if mode == "pole" and G.add_set.value != "-" else None
        b = self.model.add_bolt(point_scene, mode, set_id=set_id, trend_deg=float(G.trend.value),
                                plunge_deg=float(G.plunge.value), length_m=float(G.length.value))
        self.select_bolt(b.id)
        self._status(f"added bolt {b.id}")
        return b

    def _on_edit(self, action: str) -> None:
        m = self.model
        if action == "remove":
            if self.view.selected is None:
                raise InputError("select a bolt first")
            bid = self.view.selected
            self.view.selected = None
            m.remove_bolt(bid)
            self._status(f"removed bolt {bid}")
        elif action == "undo":
            self._status("undone" if m.undo() else "nothing to undo")
        elif action == "redo":
            self._status("redone" if m.redo() else "nothing to redo")

    def _set_length(self) -> None:
        if self.view.selected is None:
            raise InputError("select a bolt first")
        self.model.set_length(self.view.selected, float(self.gui.length.value))

    # ---- gizmo -----------------------------------------------------------------------
    def _on_gizmo(self, event) -> None:
        t = time.perf_counter()
        bid = self.view.selected
        if bid is None:
            return
        g = event.target
        snap = self.gui.snap.value if self.gui else True
        if event.phase == "start":
            self.view.dragging = True
            self.model.begin_gesture()
            return
        try:
            self.model.pose_bolt(bid, np.asarray(g.position), np.asarray(g.wxyz), snap=snap, record=False)
        except (InputError, KeyError):
            return
        if event.phase == "end":
            self.view.dragging = False
            self.view.refresh_bolts()  # gizmo back onto the snapped collar
        self.drag_ms.append((time.perf_counter() - t) * 1e3)

    # ---- cameras ---------------------------------------------------------------------
    def _on_disconnect(self, client) -> None:
        self.cameras.pop(client.client_id, None)
        self.nav.forget(client)

    def _on_connect(self, client) -> None:
        client.camera.up_direction = (0.0, 0.0, 1.0)

        @client.camera.on_update
        def _(cam) -> None:
            self.cameras[client.client_id] = (np.asarray(cam.position), np.asarray(cam.look_at))
            if self.gui and self.gui.nav_mode.value == "walk":
                self.nav.keep_eye_height(client)
            self._refresh_minimap()

    def _on_step(self, event) -> None:
        G = self.gui
        d = float(G.speed.value)
        walk = G.nav_mode.value != "fly"
        action = G.steps.value
        fwd = {"▲ forward": d, "▼ back": -d}.get(action, 0.0)
        turn = {"◀ turn": 15.0, "turn ▶": -15.0}.get(action, 0.0)
        self.nav.step(event.client, fwd, turn, walk=walk)

    def _on_goto(self, event) -> None:
        G = self.gui
        i = int(G.goto_id.value)
        try:
            pose = self.nav.bolt_pose(i) if G.goto_kind.value == "bolt" else self.nav.plane_pose(i)
        except KeyError:
            self._status(f"⚠ no {G.goto_kind.value} {i}")
            return
        self.nav.apply(event.client, pose)
        if G.goto_kind.value == "bolt":
            self._guarded(self.select_bolt, i)

    # ---- proposals -------------------------------------------------------------------
    def save_proposal(self, path) -> list[Path]:
        from . import proposal

        written = proposal.save(self.model, Path(path), self.base_stage)
        self._status("saved " + ", ".join(str(p) for p in written)
                     + ("" if self.base_stage else " (no base stage: CSV only)"))
        return written

    def load_proposal(self, path) -> None:
        from . import proposal

        self.model.set_layout(proposal.load(self.model, Path(path)), "load")
        self._status(f"loaded proposal {path}")

    # ---- lifecycle -------------------------------------------------------------------
    def stop(self) -> None:
        if self.stereo:
            self.stereo.stop()
        if self._on_model_change in self.model.listeners:
            self.model.listeners.remove(self._on_model_change)
        self.server.stop()


def wait_forever(stop: threading.Event | None = None) -> None:
    stop = stop or threading.Event()
    try:
        while not stop.wait(1.0):
            pass
    except KeyboardInterrupt:
        pass
