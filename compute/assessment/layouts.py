"""Random but drive-like bolt/plane layouts for tests and the benchmark (no simulator
needed): a drive along north, joint planes from the paper's Scan-1 fabric as star-shaped
(often concave) outlines in the rock around it, bolts in the back and walls roughly
normal to the excavation."""
from __future__ import annotations

import numpy as np

from compute.model import Bolt, JointSet, Plane
from compute.orientation import dip_dd_to_normal, line_trend_plunge, normal_to_dip_dd, plane_basis, unit

PAPER_FABRIC = [(68, 114), (75, 235), (70, 315), (62, 276), (35, 112), (66, 58)]  # dip/dd


def _scatter(n: np.ndarray, sigma_deg: float, rng: np.random.Generator) -> np.ndarray:
    return unit(n + rng.normal(0.0, np.radians(sigma_deg), size=n.shape))


def random_layout(n_bolts: int = 200, n_planes: int = 300, seed: int = 0,
                  offset=(402300.0, 7005100.0, -1240.0), max_vertices: int = 40):
    """(sets, planes, bolts) in a mine-grid frame; deterministic per seed."""
    rng = np.random.default_rng(seed)
    off = np.asarray(offset, dtype=np.float64)
    length = max(6.0, n_bolts * 0.15)  # ~1.3 bolts and 10 planes per metre of drive
    sets = []
    for i, (dip, dd) in enumerate(PAPER_FABRIC):
        n = dip_dd_to_normal(dip, dd)
        sets.append(JointSet(id=i, dip_deg=float(dip), dip_direction_deg=float(dd), normal=n.tolist(),
                             fisher_k=40.0, alpha95_deg=2.0, point_count=1000))
    planes = []
    for pid in range(n_planes):
        sid = int(rng.integers(len(sets)))
        n = _scatter(np.asarray(sets[sid].normal), 6.0, rng)[None]
        u, v = plane_basis(n)
        # centroid in a shell 0-2.5 m outside a 5 m wide, 5 m high drive
        ang = rng.uniform(0, np.pi)
        rad = 2.5 + rng.uniform(0.0, 2.5)
        c = np.array([rad * np.cos(ang), rng.uniform(0, length), 2.5 + rad * np.sin(ang)]) + off
        k = int(rng.integers(6, max_vertices + 1))
        phi = np.sort(rng.uniform(0, 2 * np.pi, k))
        r = rng.uniform(0.3, 1.8) * rng.uniform(0.5, 1.0, k)
        outline = c + (r * np.cos(phi))[:, None] * u + (r * np.sin(phi))[:, None] * v
        dip, dd = normal_to_dip_dd(n[0])
        planes.append(Plane(id=pid, set_id=sid, centroid=c.tolist(), normal=n[0].tolist(),
                            dip_deg=float(dip), dip_direction_deg=float(dd), point_count=500,
                            area_m2=float(np.pi * r.mean() ** 2), outline=outline.tolist()))
    bolts = []
    for bid in range(n_bolts):
        ang = rng.uniform(0.1, np.pi - 0.1)
        radial = np.array([np.cos(ang), 0.0, np.sin(ang)])
        collar = np.array([2.5 * np.cos(ang), rng.uniform(0, length), 2.5 + 2.5 * np.sin(ang)]) + off
        axis = _scatter(radial, 12.0, rng)
        exposed = float(rng.uniform(0.05, 0.25))
        head = collar - axis * exposed
        trend, plunge = line_trend_plunge(axis)
        status = "removed" if rng.random() < 0.03 else "asBuilt"
        length_m = float(rng.choice([1.8, 2.4, 3.0])) if rng.random() < 0.2 else None
        bolts.append(Bolt(id=bid, centroid=((collar + head) / 2).tolist(), head=head.tolist(),
                          collar=collar.tolist(), axis=axis.tolist(), exposed_length_m=exposed,
                          roof_deviation_deg=float(rng.uniform(0, 30)), trend_deg=float(trend),
                          plunge_deg=float(plunge), length_m=length_m, status=status))
    return sets, planes, bolts
