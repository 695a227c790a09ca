"""Orientation conventions shared by every stage (see docs/design.md, "Conventions").

x = east, y = north, z = up. Planes are described by dip (0-90 deg from horizontal) and
dip direction (azimuth of the downward dip line, clockwise from north), computed on the
*upward* unit normal: ``dd = atan2(nx, ny) mod 360``. Orientations are axial: n and -n
describe the same plane, so means use the orientation tensor and comparisons use
``1 - |n.m|`` (or the axial angle ``acos|n.m|``). Lines (bolts) are reported by the
trend/plunge of their downward-pointing direction (lower hemisphere).
"""
from __future__ import annotations

import math

import numpy as np

__all__ = [
    "unit",
    "upward",
    "normal_to_dip_dd",
    "dip_dd_to_normal",
    "pole_trend_plunge",
    "line_trend_plunge",
    "trend_plunge_to_vector",
    "axial_angle_deg",
    "orientation_tensor_mean",
    "fisher_stats",
    "plane_basis",
]


def unit(v: np.ndarray) -> np.ndarray:
    """Normalise vectors along the last axis. v: (..., 3) -> (..., 3)."""
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n == 0.0, 1.0, n)


def plane_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors spanning the plane of unit normal(s) n (..., 3) -> (e1, e2), each
    (..., 3): e1 = n x a / |n x a| with a = x (y for normals within 26 deg of x), e2 = n x e1.
    The one basis every stage uses (plane outlines, bolt fits, stereonet cones, USD prims,
    the simulator's faces); written out, as np.cross costs ~60 us a call."""
    n = np.asarray(n, dtype=np.float64)
    if n.ndim == 1:  # one normal: plain floats, same arithmetic as the batched path
        x, y, z = float(n[0]), float(n[1]), float(n[2])
        a, b, c = (-z, 0.0, x) if abs(x) >= 0.9 else (0.0, z, -y)
        s = math.sqrt(a * a + b * b + c * c)
        a, b, c = a / s, b / s, c / s
        return np.array([a, b, c]), np.array([y * c - z * b, z * a - x * c, x * b - y * a])
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    zero = np.zeros_like(x)
    near_x = (np.abs(x) >= 0.9)[..., None]
    e1 = np.where(near_x, np.stack([-z, zero, x], axis=-1), np.stack([zero, z, -y], axis=-1))
    e1 = e1 / np.sqrt(np.sum(e1 * e1, axis=-1, keepdims=True))
    a, b, c = e1[..., 0], e1[..., 1], e1[..., 2]
    return e1, np.stack([y * c - z * b, z * a - x * c, x * b - y * a], axis=-1)


def upward(n: np.ndarray) -> np.ndarray:
    """Flip normals with nz < 0 so that they point up. n: (..., 3)."""
    n = np.asarray(n, dtype=np.float64)
    sign = np.where(n[..., 2:3] < 0.0, -1.0, 1.0)
    return n * sign


def normal_to_dip_dd(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Plane normal(s) (..., 3), either sense -> (dip_deg, dip_direction_deg).

    A horizontal plane gets dip 0 and dip direction 0.
    """
    u = upward(unit(n))
    dip = np.degrees(np.arccos(np.clip(u[..., 2], -1.0, 1.0)))
    dd = np.degrees(np.arctan2(u[..., 0], u[..., 1])) % 360.0
    horizontal = np.hypot(u[..., 0], u[..., 1]) < 1e-12
    dd = np.where(horizontal, 0.0, dd)
    return dip, dd


def dip_dd_to_normal(dip_deg, dd_deg) -> np.ndarray:
    """(dip, dip direction) in degrees -> upward unit normal (..., 3)."""
    dip = np.radians(np.asarray(dip_deg, dtype=np.float64))
    dd = np.radians(np.asarray(dd_deg, dtype=np.float64))
    return np.stack([np.sin(dip) * np.sin(dd), np.sin(dip) * np.cos(dd), np.cos(dip)], axis=-1)


def pole_trend_plunge(dip_deg, dd_deg) -> tuple[np.ndarray, np.ndarray]:
    """Pole of a plane: trend = dd + 180 (mod 360), plunge = 90 - dip, in degrees."""
    return (np.asarray(dd_deg) + 180.0) % 360.0, 90.0 - np.asarray(dip_deg)


def line_trend_plunge(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Line direction(s) (..., 3), either sense -> trend/plunge of the downward sense (deg).

    A vertical line has plunge 90 and trend 0; a horizontal one plunge 0.
    """
    d = unit(v)
    d = -upward(d)  # downward-pointing sense (nz <= 0)
    plunge = np.degrees(np.arcsin(np.clip(-d[..., 2], -1.0, 1.0)))
    trend = np.degrees(np.arctan2(d[..., 0], d[..., 1])) % 360.0
    vertical = np.hypot(d[..., 0], d[..., 1]) < 1e-12
    return np.where(vertical, 0.0, trend), plunge


def trend_plunge_to_vector(trend_deg, plunge_deg) -> np.ndarray:
    """Trend/plunge (deg, plunge positive down) -> downward unit vector (..., 3)."""
    t = np.radians(np.asarray(trend_deg, dtype=np.float64))
    p = np.radians(np.asarray(plunge_deg, dtype=np.float64))
    return np.stack([np.cos(p) * np.sin(t), np.cos(p) * np.cos(t), -np.sin(p)], axis=-1)


def axial_angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Axial angle acos|a.b| in degrees (0-90) between direction arrays, broadcasting on (..., 3)."""
    c = np.abs(np.sum(unit(a) * unit(b), axis=-1))
    return np.degrees(np.arccos(np.clip(c, 0.0, 1.0)))


def orientation_tensor_mean(n: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Axial mean of unit vectors n (N, 3): principal eigenvector of sum(w n n^T), upward."""
    n = unit(n)
    w = np.ones(len(n)) if weights is None else np.asarray(weights, dtype=np.float64)
    t = (n * w[:, None]).T @ n
    _, vecs = np.linalg.eigh(t)
    return upward(vecs[:, -1])


def fisher_stats(n: np.ndarray, mean: np.ndarray | None = None) -> tuple[float, float]:
    """Fisher (1953) concentration K ~ (N-1)/(N-R) and alpha95 (deg) of axial unit vectors.

    Each vector is first flipped into the hemisphere of the axial mean so that R is the
    resultant length of a consistently signed sample. n: (N, 3).
    """
    n = unit(n)
    m = orientation_tensor_mean(n) if mean is None else unit(mean)
    s = np.where((n @ m) < 0.0, -1.0, 1.0)
    N = len(n)
    R = float(np.linalg.norm((n * s[:, None]).sum(axis=0)))
    if N < 2:
        return float("inf"), 0.0
    k = (N - 1) / max(N - R, 1e-12)
    # alpha95: cos(a95) = 1 - (N-R)/R * ((1/0.05)^(1/(N-1)) - 1)
    c = 1.0 - (N - R) / R * (20.0 ** (1.0 / (N - 1)) - 1.0)
    a95 = float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))
    return float(k), a95
