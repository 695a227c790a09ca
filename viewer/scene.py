"""The 3-D scene on a viser server: LOD cloud, plane meshes per set, bolts as one batched
mesh, crossed-plane highlights, labels and the transform gizmo. Scene frame = input frame
minus ``model.origin`` (float32 is then exact to ~0.01 mm)."""
from __future__ import annotations

import numpy as np

from . import colors
from .design import DesignModel
from .geometry import bar_mesh, planes_mesh, quat_from_z
from .lod import lod_indices

BAR_RADIUS_M = 0.03  # drawn radius (a real bar is 11 mm; thicker reads better on screen)
SHORT_PROTRUSION_M = 0.05  # highlighted as "short" below this exposed length
POINT_COLOURINGS = ("set", "class", "intensity", "height")
# scalar bolt colourings: value of a bolt (nan: none, grey), colour-bar range in its unit,
# and the legend's unit and scale
BOLT_SCALARS = {
    "exposed length": (lambda b: b.exposed_length_m, (0.0, 0.3), "cm", 100.0),
    "roof deviation": (lambda b: np.nan if b.roof_deviation_deg is None else b.roof_deviation_deg, (0.0, 40.0),
                       "°", 1.0),
    "confidence": (lambda b: np.nan if b.confidence is None else b.confidence, (0.5, 1.0), "", 1.0),
}
BOLT_COLOURINGS = ("cone status", *BOLT_SCALARS)


def bolt_colours(model: DesignModel, bolts, mode: str) -> tuple[np.ndarray, tuple | None]:
    """(B, 3) uint8 colours of ``bolts`` for a colouring mode and the colour-bar range."""
    if mode == "cone status":
        out = np.array([colors.STATUS_COLOURS["inside" if b.inside_cone_set_ids else "outside"]
                        for b in bolts], dtype=np.uint8).reshape(-1, 3)
        return out, None
    if mode not in BOLT_SCALARS:
        raise ValueError(f"unknown bolt colouring {mode!r}")
    value, rng = BOLT_SCALARS[mode][:2]
    v = np.array([value(b) for b in bolts], dtype=np.float64)
    return colors.scalar(v, *rng).reshape(-1, 3), rng


class SceneView:
    """Owns the scene nodes; ``refresh_bolts()`` after every layout change."""

    def __init__(self, server, model: DesignModel, max_points: int = 1_000_000, voxel_m: float = 0.0):
        self.server, self.model = server, model
        self.scene = server.scene
        self.scene.set_up_direction("+z")
        pts = model.result.points
        self.lod, self.lod_voxel = lod_indices(pts.xyz, max_points, voxel_m)
        self.cloud_xyz = (pts.xyz[self.lod] - model.origin).astype(np.float32)
        self.point_colouring, self.point_size = "set", 0.03
        self.bolt_colouring = "cone status"
        self.plane_opacity = 0.45
        self.selected: int | None = None
        self.instance_ids: list[int] = []
        self.bolt_click_cb = None
        self.labels_on = {"bolts": False, "planes": False}
        self._label_nodes: list = []
        self.cloud = self.scene.add_point_cloud(
            "/cloud", self.cloud_xyz, self.point_colours(), point_size=self.point_size,
            precision="float32", point_shape="circle", point_shading="flat")
        self.set_nodes = {}
        for s in model.sets:
            v, f = planes_mesh([p for p in model.planes if p.set_id == s.id], model.origin)
            if len(f):
                self.set_nodes[s.id] = self.scene.add_mesh_simple(
                    f"/planes/set_{s.id:02d}", v, f, color=colors.set_colour(s.id),
                    opacity=self.plane_opacity, side="double", flat_shading=True)
        self.highlight = None
        self.bolts = None
        self.gizmo = None
        self.bar_v, self.bar_f = bar_mesh()
        self.refresh_bolts()

    # ---- points ----------------------------------------------------------------------
    def point_colours(self) -> np.ndarray:
        pts, i = self.model.result.points, self.lod
        mode = self.point_colouring
        if mode == "set":
            return colors.by_set(pts.set_id[i])
        if mode == "class":
            return colors.by_class(pts.set_id[i], pts.plane_id[i], pts.bolt_id[i])
        if mode == "intensity":
            if pts.intensity is None:
                return np.tile(colors.NO_SET, (len(i), 1))
            return colors.scalar(pts.intensity[i], cmap="gray")
        if mode == "height":
            return colors.scalar(self.cloud_xyz[:, 2])
        raise ValueError(f"unknown point colouring {mode!r}")

    def set_point_colouring(self, mode: str) -> None:
        self.point_colouring = mode
        self.cloud.colors = self.point_colours()

    def set_point_size(self, size: float) -> None:
        self.point_size = float(size)
        self.cloud.point_size = self.point_size

    # ---- planes ----------------------------------------------------------------------
    def set_visible(self, set_id: int, visible: bool) -> None:
        if set_id in self.set_nodes:
            self.set_nodes[set_id].visible = visible

    def set_plane_opacity(self, opacity: float) -> None:
        self.plane_opacity = float(opacity)
        for node in self.set_nodes.values():
            node.opacity = self.plane_opacity

    def _refresh_highlight(self) -> None:
        ids = []
        if self.selected is not None:
            try:
                ids = self.model.bolt(self.selected).crossed_plane_ids
            except KeyError:
                ids = []
        planes = [self.model.plane_by_id[i] for i in ids if i in self.model.plane_by_id]
        if self.highlight is not None:
            self.highlight.remove()
            self.highlight = None
        if planes:
            v, f = planes_mesh(planes, self.model.origin)
            self.highlight = self.scene.add_mesh_simple(
                "/highlight", v, f, color=colors.HIGHLIGHT, opacity=0.85, side="double")

    # ---- bolts -----------------------------------------------------------------------
    def bolt_transforms(self, bolts):
        """Per bolt: position (head), wxyz (+Z -> axis), scale (r, r, length), scene frame."""
        m = self.model
        if not bolts:
            return np.zeros((0, 3)), np.zeros((0, 4)), np.zeros((0, 3))
        heads = np.array([b.head for b in bolts]) - m.origin
        axes = np.array([b.axis for b in bolts])
        lengths = np.array([m.length(b) for b in bolts])
        scales = np.c_[np.full(len(bolts), BAR_RADIUS_M), np.full(len(bolts), BAR_RADIUS_M), lengths]
        return heads, quat_from_z(axes), scales

    def refresh_bolts(self) -> None:
        """Redraw bolts (positions, colours), highlights, labels and the gizmo pose.

        Under the model's lock: GUI callbacks, the XR websocket and API callers run in
        different threads, and two redraws must not interleave (one may replace the
        batched mesh the other is writing to)."""
        with self.model.lock:
            self._refresh_bolts()

    def _refresh_bolts(self) -> None:
        bolts = self.model.active()
        self.instance_ids = [b.id for b in bolts]
        pos, wxyz, scale = self.bolt_transforms(bolts)
        cols, _ = bolt_colours(self.model, bolts, self.bolt_colouring)
        cols = cols.copy()
        for k, b in enumerate(bolts):
            if b.exposed_length_m < SHORT_PROTRUSION_M and self.bolt_colouring == "cone status":
                cols[k] = colors.STATUS_COLOURS["short"]
            if b.id == self.selected:
                cols[k] = colors.SELECTED
        with self.server.atomic():
            if self.bolts is not None and len(self.bolts.batched_positions) == len(bolts) and len(bolts):
                self.bolts.batched_positions = pos.astype(np.float32)
                self.bolts.batched_wxyzs = wxyz.astype(np.float32)
                self.bolts.batched_scales = scale.astype(np.float32)
                self.bolts.batched_colors = cols
            else:
                if self.bolts is not None:
                    self.bolts.remove()
                    self.bolts = None
                if len(bolts):
                    self.bolts = self.scene.add_batched_meshes_simple(
                        "/bolts", self.bar_v, self.bar_f, batched_wxyzs=wxyz, batched_positions=pos,
                        batched_scales=scale, batched_colors=cols, lod="off")
                    self.bolts.on_click(self._on_bolt_click)
            self._refresh_highlight()
            self._refresh_labels()
            self._place_gizmo()

    def _on_bolt_click(self, event) -> None:
        i = event.instance_index
        if i is None or i >= len(self.instance_ids) or self.bolt_click_cb is None:
            return
        self.bolt_click_cb(self.instance_ids[i], event)

    def select(self, bolt_id: int | None) -> None:
        self.selected = bolt_id
        self.refresh_bolts()

    # ---- gizmo -----------------------------------------------------------------------
    def _place_gizmo(self) -> None:
        b = None
        if self.selected is not None:
            try:
                b = self.model.bolt(self.selected)
            except KeyError:
                b = None
        if b is None or b.status == "removed":
            if self.gizmo is not None:
                self.gizmo.visible = False
            return
        pos = self.model.to_scene(b.collar)
        wxyz = quat_from_z(np.asarray(b.axis))[0]
        if self.gizmo is None:
            self.gizmo = self.scene.add_transform_controls(
                "/gizmo", scale=0.8, position=pos, wxyz=wxyz, depth_test=False, disable_sliders=True)
            if self.gizmo_cb is not None:
                self.gizmo.on_update(self.gizmo_cb)
        elif not getattr(self, "dragging", False):
            self.gizmo.position = pos
            self.gizmo.wxyz = wxyz
        self.gizmo.visible = True

    gizmo_cb = None

    # ---- labels ----------------------------------------------------------------------
    def set_labels(self, kind: str, on: bool) -> None:
        self.labels_on[kind] = bool(on)
        self._refresh_labels()

    def _refresh_labels(self) -> None:
        for n in self._label_nodes:
            n.remove()
        self._label_nodes = []
        m = self.model
        if self.labels_on["bolts"]:
            for b in m.active():
                txt = f"B{b.id} {b.exposed_length_m * 100:.0f} cm"
                self._label_nodes.append(self.scene.add_label(f"/labels/bolt_{b.id}", txt,
                                                              position=m.to_scene(b.head)))
        if self.labels_on["planes"]:
            for p in m.planes:
                txt = f"P{p.id} S{p.set_id} {p.dip_deg:.0f}/{p.dip_direction_deg:03.0f}"
                self._label_nodes.append(self.scene.add_label(f"/labels/plane_{p.id}", txt,
                                                              position=m.to_scene(p.centroid)))
