"""Camera presets, first-person walk/fly and the plan-view minimap (scene frame)."""
from __future__ import annotations

import time

import numpy as np

from . import colors
from .design import DesignModel

EYE_HEIGHT_M = 1.7
POSE_ECHO_S = 2.0  # how long a pose set here waits for the browser to report it back
POSE_ECHO_M = 0.25  # a report this close to that pose is its echo (the user may be moving)


class Navigator:
    """Camera poses for the drive of ``model``; ``apply(client, pose)`` sets one."""

    def __init__(self, model: DesignModel, eye_height: float = EYE_HEIGHT_M):
        self.model, self.surface, self.eye = model, model.surface, eye_height
        s = self.surface
        self.length = float(np.ptp(s.xyz @ s.drive_dir))
        self.across = np.cross([0.0, 0.0, 1.0], s.drive_dir)
        self._pending: dict[int, tuple[np.ndarray, float]] = {}  # client id -> (position set, time)

    def eye_at(self, x: float, y: float) -> float:
        return self.surface.floor_z(x, y) + self.eye

    def presets(self) -> dict[str, dict]:
        s, d = self.surface, self.surface.drive_dir
        c = s.centre.copy()
        eye_c = np.array([c[0], c[1], self.eye_at(c[0], c[1])])
        start = c - d * (0.5 * self.length - 0.5)
        start[2] = self.eye_at(start[0], start[1])
        end = c + d * 0.5 * self.length
        end[2] = start[2]
        span = max(self.length, 5.0)
        return {
            "look up at the back": dict(position=eye_c, look_at=eye_c + np.array([0, 0, 3.0]) + 0.3 * d, up=d),
            "along the drive": dict(position=start, look_at=end, up=(0, 0, 1)),
            "reset": dict(position=c - self.across * 0.9 * span + np.array([0, 0, 0.5 * span]) - d * 0.3 * span,
                          look_at=c, up=(0, 0, 1)),
        }

    def bolt_pose(self, bolt_id: int, offset_m: float = 2.5) -> dict:
        """Stand on the drive's centre line at eye height, ``offset_m`` along the drive from
        the bolt (towards the middle of the drive), and look at its exposed end: the bar is
        seen from the side, not end-on."""
        b = self.model.bolt(bolt_id)
        s, d = self.surface, self.surface.drive_dir
        head = self.model.to_scene(b.head)
        t = float(np.dot(head - s.centre, d))
        t += -offset_m if t > 0 else offset_m
        pos = s.centre + d * t
        pos[2] = self.eye_at(pos[0], pos[1])
        return dict(position=pos, look_at=head, up=(0, 0, 1))

    def plane_pose(self, plane_id: int) -> dict:
        p = self.model.plane_by_id[plane_id]
        c = self.model.to_scene(p.centroid)
        n = np.asarray(p.normal)
        if np.dot(n, self.surface.inward(c)) < 0:
            n = -n
        pos = c + n * 4.0
        pos[2] = max(pos[2], self.surface.floor_z(pos[0], pos[1]) + 0.5)
        return dict(position=pos, look_at=c, up=(0, 0, 1))

    def apply(self, client, pose: dict) -> None:
        """Send ``pose`` (position, look_at, up; scene frame) to ``client``'s camera."""
        self._pending[client.client_id] = (np.asarray(pose["position"], dtype=np.float64), time.monotonic())
        self._send(client, pose)

    @staticmethod
    def _send(client, pose: dict) -> None:
        with client.atomic():
            client.camera.up_direction = tuple(float(v) for v in pose["up"])
            client.camera.position = tuple(float(v) for v in pose["position"])
            client.camera.look_at = tuple(float(v) for v in pose["look_at"])

    def forget(self, client) -> None:
        """Drop what is kept for ``client`` (it disconnected)."""
        self._pending.pop(client.client_id, None)

    def _stale(self, client, p: np.ndarray) -> bool:
        """True if ``p`` is a camera report sent before the browser had the last pose set here.

        Such a report overwrites the server's copy of the camera for a moment; correcting it
        would send the old pose back and undo the new one (a preset chosen in walk mode)."""
        sent = self._pending.get(client.client_id)
        if sent is None:
            return False
        if np.linalg.norm(p - sent[0]) < POSE_ECHO_M or time.monotonic() - sent[1] > POSE_ECHO_S:
            del self._pending[client.client_id]
            return False
        return True

    def keep_eye_height(self, client) -> bool:
        """Walk mode: put the camera back at eye height above the floor (True if moved)."""
        p = np.asarray(client.camera.position, dtype=np.float64)
        if self._stale(client, p):
            return False
        want = self.eye_at(p[0], p[1])
        dz = want - p[2]
        if abs(dz) < 0.05:
            return False
        la = np.asarray(client.camera.look_at, dtype=np.float64)
        # not a new pose to wait for: a report sent before this correction arrives is corrected
        # the same way again, so walking with the keys stays at eye height frame by frame
        self._send(client, dict(position=p + [0, 0, dz], look_at=la + [0, 0, dz], up=client.camera.up_direction))
        return True

    def step(self, client, forward: float = 0.0, turn_deg: float = 0.0, walk: bool = True) -> None:
        """Move the camera ``forward`` metres along its horizontal view direction and/or turn it."""
        p = np.asarray(client.camera.position, dtype=np.float64)
        la = np.asarray(client.camera.look_at, dtype=np.float64)
        v = la - p
        if turn_deg:
            a = np.radians(turn_deg)
            c, s = np.cos(a), np.sin(a)
            v = np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])
        h = np.array([v[0], v[1], 0.0])
        h = h / (np.linalg.norm(h) or 1.0)
        p = p + h * forward
        if walk:
            p[2] = self.eye_at(p[0], p[1])
        self.apply(client, dict(position=p, look_at=p + v, up=(0, 0, 1)))


class Minimap:
    """Plan view (H, W, 3) uint8: cloud density (drawn once), bolts (green inside / red
    outside a cone, yellow selected) and each client's camera (blue dot with a view tick).
    ``render`` only stamps the dots on a copy of the background (~1 ms per drag event)."""

    def __init__(self, cloud_xyz: np.ndarray, size: int = 220):
        self.size = size
        self.lo = cloud_xyz[:, :2].min(axis=0) - 1.0
        hi = cloud_xyz[:, :2].max(axis=0) + 1.0
        self.scale = (size - 1) / float(max(hi - self.lo))
        img = np.full((size, size, 3), 25, np.uint8)
        x, y = self.px(cloud_xyz[:: max(1, len(cloud_xyz) // 100_000)])
        dens = np.zeros((size, size))
        np.add.at(dens, (y, x), 1.0)
        g = (np.sqrt(dens / max(dens.max(), 1.0)) * 180).astype(np.uint8)
        self.background = np.maximum(img, g[..., None])

    def px(self, xy):
        xy = (np.atleast_2d(xy)[:, :2] - self.lo) * self.scale
        n = self.size - 1
        return np.clip(xy[:, 0], 0, n).astype(int), np.clip(n - xy[:, 1], 0, n).astype(int)

    def render(self, model: DesignModel, cameras: list, selected: int | None = None) -> np.ndarray:
        img = self.background.copy()

        def dot(ix, iy, col, r=2):
            img[max(iy - r, 0):iy + r + 1, max(ix - r, 0):ix + r + 1] = col
        bolts = model.active()
        if bolts:
            bx, by = self.px(np.array([b.collar for b in bolts]) - model.origin)
            for b, ix, iy in zip(bolts, bx, by):
                col = colors.SELECTED if b.id == selected else ((40, 200, 80) if b.inside_cone_set_ids else (230, 40, 40))
                dot(int(ix), int(iy), col, 2)
        for pos, look in cameras:
            d = np.asarray(look[:2], float) - np.asarray(pos[:2], float)
            d = d / (np.linalg.norm(d) or 1.0)
            tx, ty = self.px(np.asarray(pos[:2]) + d * (np.arange(1, 9)[:, None] / self.scale))
            for ix, iy in zip(tx, ty):
                dot(int(ix), int(iy), (80, 160, 255), 0)
            cx, cy = self.px(pos)
            dot(int(cx[0]), int(cy[0]), (80, 160, 255), 3)
        return img


def minimap(model: DesignModel, cloud_xyz: np.ndarray, cameras: list, size: int = 220,
            selected: int | None = None) -> np.ndarray:
    """One-off plan view (see :class:`Minimap`)."""
    return Minimap(cloud_xyz, size).render(model, cameras, selected)
