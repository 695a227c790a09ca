"""Drive frame and design profile.

Local frame ("scene frame"): metres, x east, y north, z up, origin on the drive axis at the
start of the drive (floor level). Drive coordinates: ``s`` along the trend, ``v`` to the
right (looking along the trend), ``z`` up. The design profile is vertical walls up to the
springline and an elliptical back tangent to them, so the outward normal is continuous.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DriveFrame:
    trend_deg: float
    grade: float

    @property
    def es(self) -> np.ndarray:
        t = np.radians(self.trend_deg)
        return np.array([np.sin(t), np.cos(t), 0.0])

    @property
    def ev(self) -> np.ndarray:
        t = np.radians(self.trend_deg)
        return np.array([np.cos(t), -np.sin(t), 0.0])

    def to_scene(self, s, v, z) -> np.ndarray:
        """Drive coords (...) -> scene xyz (..., 3); the grade lifts z by grade * s."""
        s, v, z = (np.asarray(a, dtype=np.float64) for a in (s, v, z))
        zz = z + self.grade * s
        return s[..., None] * self.es + v[..., None] * self.ev + zz[..., None] * np.array([0, 0, 1.0])

    def dir_to_scene(self, ds, dv, dz) -> np.ndarray:
        """Direction in drive coords (ignoring grade shear; grade is small) -> scene (..., 3)."""
        ds, dv, dz = (np.asarray(a, dtype=np.float64) for a in (ds, dv, dz))
        return ds[..., None] * self.es + dv[..., None] * self.ev + dz[..., None] * np.array([0, 0, 1.0])

    def from_scene(self, xyz) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        xyz = np.asarray(xyz, dtype=np.float64)
        s = xyz @ self.es
        v = xyz @ self.ev
        return s, v, xyz[..., 2] - self.grade * s


@dataclass(frozen=True)
class Profile:
    """Design cross-section, parametrised by arc length t from the left wall foot."""

    width: float
    height: float
    wall_height: float
    foot: float = -0.45  # walls continue below the floor so that they meet it without gaps

    @property
    def rise(self) -> float:
        return self.height - self.wall_height

    def _arc_table(self, n: int = 4001):
        a = self.width / 2.0
        b = self.rise
        phi = np.linspace(np.pi, 0.0, n)  # left springline -> crown -> right springline
        v = a * np.cos(phi)
        z = self.wall_height + b * np.sin(phi)
        seg = np.hypot(np.diff(v), np.diff(z))
        return phi, np.concatenate([[0.0], np.cumsum(seg)])

    @property
    def wall_len(self) -> float:
        return self.wall_height - self.foot

    @property
    def arc_len(self) -> float:
        return float(self._arc_table()[1][-1])

    @property
    def total_len(self) -> float:
        return 2 * self.wall_len + self.arc_len

    def at(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """t (N,) -> v, z, outward normal (nv, nz) of the design profile at arc length t."""
        t = np.asarray(t, dtype=np.float64)
        a, b = self.width / 2.0, self.rise
        wl, al = self.wall_len, self.arc_len
        v = np.empty_like(t)
        z = np.empty_like(t)
        nv = np.empty_like(t)
        nz = np.empty_like(t)
        left = t < wl
        right = t > wl + al
        arc = ~(left | right)
        v[left], z[left], nv[left], nz[left] = -a, self.foot + t[left], -1.0, 0.0
        tr = t[right] - wl - al
        v[right], z[right], nv[right], nz[right] = a, self.wall_height - tr, 1.0, 0.0
        phi_tab, len_tab = self._arc_table()
        phi = np.interp(t[arc] - wl, len_tab, phi_tab)
        v[arc] = a * np.cos(phi)
        z[arc] = self.wall_height + b * np.sin(phi)
        gv, gz = np.cos(phi) / a, np.sin(phi) / b  # gradient of the ellipse equation
        g = np.hypot(gv, gz)
        nv[arc], nz[arc] = gv / g, gz / g
        return v, z, nv, nz

    def location(self, t: np.ndarray) -> np.ndarray:
        """'wall' or 'back' for arc lengths t."""
        t = np.asarray(t)
        out = np.full(t.shape, "back", dtype=object)
        out[(t < self.wall_len) | (t > self.wall_len + self.arc_len)] = "wall"
        return out
