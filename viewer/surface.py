"""The rock surface as the viewer sees it: a KD-tree over the cloud (scene frame).

Used to snap bolt collars onto the rock, to estimate the local orientation at a point,
to pick the rock under a click ray (viser does not ray-cast point clouds), and to keep a
walking camera at eye height above the floor. Coordinates are in the *scene frame*
(input frame minus ``origin``), float64, metres.
"""
from __future__ import annotations

import numpy as np

from compute.orientation import normal_to_dip_dd, unit


class Surface:
    """xyz: (N, 3) scene-frame points; set_id, plane_id, bolt_id: (N,) int (-1 none)."""

    def __init__(self, xyz: np.ndarray, set_id=None, plane_id=None, bolt_id=None,
                 max_tree_points: int = 2_000_000):
        from scipy.spatial import cKDTree

        xyz = np.asarray(xyz, dtype=np.float64)
        n = len(xyz)
        if n < 10:
            raise ValueError(f"surface: need at least 10 points, got {n}")
        # the tree holds at most max_tree_points (a stride subsample of larger clouds)
        self.idx = np.arange(n) if n <= max_tree_points else np.linspace(0, n - 1, max_tree_points).astype(np.int64)
        self.xyz = xyz[self.idx]
        fill = np.full(n, -1, dtype=np.int32)
        self.set_id = (fill if set_id is None else np.asarray(set_id, np.int32))[self.idx]
        self.plane_id = (fill if plane_id is None else np.asarray(plane_id, np.int32))[self.idx]
        self.bolt_id = (fill if bolt_id is None else np.asarray(bolt_id, np.int32))[self.idx]
        self.rock = self.bolt_id < 0  # snapping and normals ignore bolt points
        self.tree = cKDTree(self.xyz[self.rock] if self.rock.sum() >= 10 else self.xyz)
        self.tree_xyz = self.tree.data
        sample = self.tree_xyz[:: max(1, len(self.tree_xyz) // 2000)]
        self.spacing = float(np.median(self.tree.query(sample, k=2)[0][:, 1]))  # point spacing, m
        self.lo, self.hi = self.xyz.min(axis=0), self.xyz.max(axis=0)
        self.centre = 0.5 * (self.lo + self.hi)
        self.drive_dir = self._drive_direction()
        self._floor = self._floor_grid(0.5)

    # ---- drive geometry ------------------------------------------------------------
    def _drive_direction(self) -> np.ndarray:
        """Unit horizontal direction of the drive's long axis (PCA of x, y)."""
        xy = self.xyz[:: max(1, len(self.xyz) // 50_000), :2]
        xy = xy - xy.mean(axis=0)
        _, vecs = np.linalg.eigh(xy.T @ xy)
        d = vecs[:, -1]
        return np.array([d[0], d[1], 0.0]) / np.linalg.norm(d)

    def inward(self, p: np.ndarray) -> np.ndarray:
        """Unit direction from p towards the drive's centre line (into the opening)."""
        p = np.asarray(p, dtype=np.float64)
        c = self.centre + self.drive_dir * np.dot(p - self.centre, self.drive_dir)
        c[2] = self.floor_z(p[0], p[1]) + 0.5 * (self.hi[2] - self.lo[2])
        return unit(c - p)

    def _floor_grid(self, cell: float):
        """Low z per (x, y) cell: 5th percentile of the points there (walls reach the floor)."""
        ij = np.floor((self.xyz[:, :2] - self.lo[:2]) / cell).astype(np.int64)
        shape = ij.max(axis=0) + 1
        key = ij[:, 0] * shape[1] + ij[:, 1]
        order = np.lexsort((self.xyz[:, 2], key))
        k, z = key[order], self.xyz[order, 2]
        starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
        counts = np.diff(np.r_[starts, len(k)])
        grid = np.full(int(shape[0] * shape[1]), np.nan)
        grid[k[starts]] = z[starts + (counts * 0.05).astype(np.int64)]
        return cell, shape, grid.reshape(shape)

    def floor_z(self, x: float, y: float, reach: float = 3.0) -> float:
        """Floor height near (x, y): the lowest cell value within ``reach`` metres."""
        cell, shape, grid = self._floor
        i, j = (np.array([x, y]) - self.lo[:2]) / cell
        r = int(np.ceil(reach / cell))
        i0, i1 = int(np.clip(i - r, 0, shape[0])), int(np.clip(i + r + 1, 0, shape[0]))
        j0, j1 = int(np.clip(j - r, 0, shape[1])), int(np.clip(j + r + 1, 0, shape[1]))
        win = grid[i0:i1, j0:j1]
        if win.size == 0 or np.all(np.isnan(win)):
            return float(self.lo[2])
        return float(np.nanmin(win))

    # ---- local surface -------------------------------------------------------------
    def local_plane(self, p: np.ndarray, radius: float = 0.25, min_points: int = 8):
        """Plane through the rock near p: (centroid (3,), unit normal (3,) facing the opening)."""
        p = np.asarray(p, dtype=np.float64)
        nb = self.tree.query_ball_point(p, radius)
        if len(nb) < min_points:
            _, nb = self.tree.query(p, k=min(min_points * 2, len(self.tree_xyz)))
            nb = np.atleast_1d(nb)
        q = self.tree_xyz[nb]
        c = q.mean(axis=0)
        _, vecs = np.linalg.eigh((q - c).T @ (q - c))
        n = vecs[:, 0]
        if np.dot(n, self.inward(c)) < 0:
            n = -n
        return c, n

    def snap(self, p: np.ndarray, radius: float = 0.25) -> tuple[np.ndarray, np.ndarray]:
        """Nearest point on the rock surface to p: (point (3,), normal (3,) facing the opening)."""
        p = np.asarray(p, dtype=np.float64)
        _, i = self.tree.query(p)
        c, n = self.local_plane(self.tree_xyz[i], radius)
        q = self.tree_xyz[i]
        return q - np.dot(q - c, n) * n, n

    def orientation(self, p: np.ndarray, radius: float = 0.25) -> dict:
        """Local orientation of the rock at p: normal, dip and dip direction (deg)."""
        _, n = self.local_plane(p, radius)
        dip, dd = normal_to_dip_dd(n)
        return {"normal": n, "dip_deg": float(dip), "dip_direction_deg": float(dd)}

    def labels_at(self, p: np.ndarray) -> dict:
        """set_id / plane_id / bolt_id of the cloud point nearest to p."""
        from scipy.spatial import cKDTree  # noqa: F401  (tree of all points built lazily)

        if not hasattr(self, "_all_tree"):
            self._all_tree = cKDTree(self.xyz)
        d, i = self._all_tree.query(np.asarray(p, dtype=np.float64))
        return {"set_id": int(self.set_id[i]), "plane_id": int(self.plane_id[i]),
                "bolt_id": int(self.bolt_id[i]), "distance_m": float(d)}

    def pick(self, origin, direction, tol: float | None = None, max_range: float = 200.0,
             angular_tol_rad: float = 0.004) -> np.ndarray | None:
        """First cloud point hit by a ray (scene frame), or None.

        The ray is marched in steps of the hit tolerance, which grows with range
        (``tol + range * angular_tol_rad``, about a pixel at 60 deg FOV); each step asks
        the KD-tree for a point within the tolerance (default: 5 cm, or twice the point
        spacing on sparser clouds).
        """
        tol = max(0.05, 2.0 * self.spacing) if tol is None else tol
        o = np.asarray(origin, dtype=np.float64)
        d = unit(np.asarray(direction, dtype=np.float64))
        # clip the ray to the cloud's bounding box (grown by the tolerance)
        lo, hi = self.lo - 1.0, self.hi + 1.0
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo - o) / d, (hi - o) / d
        tmin = np.nanmax(np.minimum(t1, t2))
        tmax = min(np.nanmin(np.maximum(t1, t2)), max_range)
        t = max(tmin, 0.0)
        if tmax <= t:
            return None
        ts = [t]
        while ts[-1] < tmax:
            ts.append(ts[-1] + 0.7 * (tol + ts[-1] * angular_tol_rad))
        ts = np.asarray(ts)
        samples = o + ts[:, None] * d
        r = tol + ts * angular_tol_rad
        dist, idx = self.tree.query(samples, distance_upper_bound=float(r.max()))
        hit = np.flatnonzero(dist <= r)
        if len(hit) == 0:
            return None
        return self.tree_xyz[idx[hit[0]]].copy()
