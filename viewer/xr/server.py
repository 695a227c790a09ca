"""The WebXR page's server: static files (the page, three.js, iwer for tests), the scene
(scene.glb + the viewer's LOD cloud) and a small websocket of ours on one port.

Protocol (JSON text frames on ``/ws``): the server sends ``{"type": "state", ...}`` on
connect and after every layout change; the page sends ``{"type": "select", "bolt": id}``
and ``{"type": "move", "bolt": id, "phase": "start"|"update"|"end", "point": [x, y, z]}``
(scene frame, Z up), which the viewer process snaps onto the rock, assesses and
broadcasts to every headset page and every viser client.
"""
from __future__ import annotations

import json
import mimetypes
import threading
from pathlib import Path

import numpy as np

from compute.errors import InputError

from .. import colors
from ..scene import bolt_colours

HERE = Path(__file__).resolve().parent
STATIC = HERE / "static"
NODE = HERE / "node_modules"
ROUTES = {"/": STATIC / "index.html", "/xr.js": STATIC / "xr.js",
          "/vendor/iwer.module.js": NODE / "iwer" / "build" / "iwer.module.js"}


def cloud_bytes(xyz: np.ndarray, rgb: np.ndarray) -> bytes:
    """uint32 N, then N*3 float32 xyz (scene frame), then N*3 uint8 rgb."""
    n = len(xyz)
    return np.uint32(n).tobytes() + np.ascontiguousarray(xyz, np.float32).tobytes() + \
        np.ascontiguousarray(rgb, np.uint8).tobytes()


def planes_glb(model) -> bytes:
    """A glTF binary of the plane meshes (one node per set) in the scene frame, Y up."""
    import trimesh

    from ..geometry import planes_mesh

    scene = trimesh.Scene()
    for s in model.sets:
        v, f = planes_mesh([p for p in model.planes if p.set_id == s.id], model.origin)
        if len(f):
            mesh = trimesh.Trimesh(v, np.vstack([f, f[:, ::-1]]), process=False)
            mesh.visual.face_colors = (*colors.set_colour(s.id), 150)
            scene.add_geometry(mesh, node_name=f"Set_{s.id:02d}", geom_name=f"Set_{s.id:02d}")
    if not scene.geometry:
        scene.add_geometry(trimesh.creation.box((0.01, 0.01, 0.01)), node_name="empty")
    return scene.export(file_type="glb")


class XRServer:
    """Serves the XR page for ``model`` (shared with the viser ``app``) on ``port``."""

    def __init__(self, model, app, host: str = "127.0.0.1", port: int = 0, folder: Path | None = None):
        from websockets.sync.server import serve

        if not (NODE / "three" / "build" / "three.module.js").is_file():
            raise InputError(f"XR page: three.js is not installed in {NODE} (run `make setup`, "
                             "which runs `npm ci` there), or pass --xr-port -1")
        self.model, self.app = model, app
        self.folder = folder
        self.clients: set = set()
        self.moves = 0  # move messages handled
        self.gestures = 0  # grab gestures finished (phase "end")
        self.selected: int | None = None
        self._lock = threading.Lock()
        self._glb: bytes | None = None
        self._glb = self._scene_glb()
        self._cloud = cloud_bytes(app.view.cloud_xyz, colors.by_set(model.result.points.set_id[app.view.lod]))
        try:
            self._ws = serve(self._handle, host, port, process_request=self._http, max_size=2 ** 20)
        except OSError as e:
            raise InputError(f"XR page: cannot listen on {host}:{port} ({e}); choose --xr-port") from None
        self.port = self._ws.socket.getsockname()[1]
        self._thread = threading.Thread(target=self._ws.serve_forever, name="xr-server", daemon=True)
        self._thread.start()
        model.listeners.append(self._on_change)

    def _scene_glb(self) -> bytes:
        """The result's scene.glb (its frame: usd_export's stage offset, Y up) when the
        folder has one, else the plane meshes made here in the scene frame."""
        f = self.folder / "scene.glb" if self.folder else None
        if f is not None and f.is_file():
            try:
                from usd_export.geometry import stage_offset

                self.glb_offset = (stage_offset(self.model.result) - self.model.origin).tolist()
                return f.read_bytes()
            except ImportError:
                pass
        self.glb_offset = [0.0, 0.0, 0.0]
        return planes_glb(self.model)

    glb_offset = None

    # ---- HTTP ------------------------------------------------------------------------
    def _file(self, path: str) -> tuple[bytes, str] | None:
        if path in ROUTES:
            f = ROUTES[path]
        elif path.startswith("/three/"):
            f = (NODE / "three" / path[len("/three/"):]).resolve()
            if not str(f).startswith(str((NODE / "three").resolve()) + "/"):
                return None  # no escaping the package folder
        elif path == "/state.json":
            return json.dumps(self.state()).encode(), "application/json"
        elif path == "/cloud.bin":
            return self._cloud, "application/octet-stream"
        elif path == "/scene.glb":
            if self._glb is None:
                self._glb = self._scene_glb()
            return self._glb, "model/gltf-binary"
        else:
            return None
        if not f.is_file():
            return None
        ctype = "text/javascript" if f.suffix == ".js" else (mimetypes.guess_type(f.name)[0] or "application/octet-stream")
        return f.read_bytes(), ctype

    def _http(self, connection, request):
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        path = request.path.split("?", 1)[0]
        if path == "/ws":
            return None  # the websocket handshake goes on
        found = self._file(path)
        if found is None:
            return connection.respond(404, f"not found: {path}\n")
        body, ctype = found
        headers = Headers([("Content-Type", ctype), ("Content-Length", str(len(body))),
                           ("Cache-Control", "no-cache"), ("Connection", "close")])
        return Response(200, "OK", headers, body)

    # ---- state -----------------------------------------------------------------------
    def state(self) -> dict:
        m = self.model
        with m.lock:
            bolts = m.active()
            cols, _ = bolt_colours(m, bolts, "cone status")
            out = []
            for b, c in zip(bolts, cols):
                head = m.to_scene(b.head)
                tip = head + np.asarray(b.axis) * m.length(b)
                out.append({"id": b.id, "head": head.round(4).tolist(), "tip": tip.round(4).tolist(),
                            "color": [int(x) for x in c], "status": b.status,
                            "inside": b.inside_cone_set_ids, "crossed": b.crossed_plane_ids,
                            "exposed_cm": round(b.exposed_length_m * 100, 1),
                            "deviation_deg": None if b.roof_deviation_deg is None else round(b.roof_deviation_deg, 1),
                            "trend": round(b.trend_deg), "plunge": round(b.plunge_deg)})
            c = m.counts()
            start_bolt = self.selected  # else the highest bolt: one in the back, looked up at
            if start_bolt is None and bolts:
                start_bolt = max(bolts, key=lambda b: (b.head[2], -b.id)).id
            # stand on the floor of the drive's centre line, level with the start bolt
            srf = m.surface
            stand, look = srf.centre.copy(), srf.centre.copy()
            if start_bolt is not None:
                look = m.to_scene(m.bolt(start_bolt).head)
                stand = srf.centre + srf.drive_dir * float(np.dot(look - srf.centre, srf.drive_dir))
            stand[2] = srf.floor_z(stand[0], stand[1])
            return {"type": "state", "bolts": out, "selected": self.selected, "moves": self.moves,
                    "counts": {"bolts": c.bolts, "outside_all_cones": c.outside_all_cones,
                               "unsupported_set_ids": c.unsupported_set_ids},
                    "stand": stand.round(3).tolist(), "look": look.round(3).tolist(), "glb_offset": self.glb_offset, "eval_ms": round(m.eval_ms, 2)}

    def _broadcast(self, msg: dict) -> None:
        text = json.dumps(msg)
        for ws in list(self.clients):
            try:
                ws.send(text)
            except Exception:
                self.clients.discard(ws)

    def _on_change(self, what: str) -> None:
        self._broadcast(self.state())

    # ---- websocket -------------------------------------------------------------------
    def _handle(self, ws) -> None:
        self.clients.add(ws)
        try:
            ws.send(json.dumps(self.state()))
            for text in ws:
                try:
                    self.handle_message(json.loads(text))
                except (InputError, KeyError, ValueError, TypeError) as e:
                    ws.send(json.dumps({"type": "error", "message": str(e)}))
        finally:
            self.clients.discard(ws)

    def handle_message(self, msg: dict) -> None:
        kind = msg.get("type")
        if kind == "select":
            bid = msg.get("bolt")
            self.selected = None if bid is None else int(bid)
            self.app.select_bolt(self.selected)
            self._broadcast(self.state())
        elif kind == "move":
            bid, phase = int(msg["bolt"]), msg.get("phase", "update")
            p = np.asarray(msg["point"], dtype=np.float64).reshape(3)
            if phase == "start":
                self.model.begin_gesture()
            try:
                self.model.move_bolt(bid, p, snap=True, record=False)
                with self._lock:
                    self.moves += 1
            finally:  # a release over empty space still ends the grab (its point is refused)
                with self._lock:
                    self.gestures += phase == "end"
        else:
            raise ValueError(f"unknown message type {kind!r}")

    def stop(self) -> None:
        if self._on_change in self.model.listeners:
            self.model.listeners.remove(self._on_change)
        self._ws.shutdown()
