"""A small hand-made result (no pipeline needed) for the viewer's tests and a quick look.

A 5 m wide drive along north with vertical walls and a semicircular back, at a mine-grid
offset; three joint sets with square planes in the rock behind the surface, and a few
bolts in the back and the east wall. Set 0 (sub-horizontal bedding) holds the vertical
back bolts in its cone, set 1 (steep, dipping east) the east-wall bolt, and set 2 has
no bolt in its cone (unsupported), so edits change the assessment in known ways.
"""
from __future__ import annotations

import numpy as np

from compute.model import InputInfo, JointSet, Plane, PointCloud, Result
from compute.orientation import dip_dd_to_normal, normal_to_dip_dd, unit

from .geometry import make_bolt

OFFSET = np.array([402310.0, 7005120.0, -1240.0])
WIDTH, WALL, LENGTH = 5.0, 2.5, 12.0  # drive width, wall height, length (m)
SETS = [(8.0, 40.0), (80.0, 90.0), (60.0, 300.0)]  # dip / dip direction


def _surface_points(n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """n points on walls + back (local frame, drive floor at z=0, x across, y along)."""
    r = WIDTH / 2
    wall_len, arch_len = 2 * WALL, np.pi * r
    u = rng.uniform(0, wall_len + arch_len, n)
    y = rng.uniform(0, LENGTH, n)
    p = np.zeros((n, 3))
    normal = np.zeros((n, 3))  # facing into the opening
    w = u < wall_len
    east = w & (u < WALL)
    west = w & ~east
    p[east] = np.c_[np.full(east.sum(), r), y[east], u[east]]
    normal[east] = [-1, 0, 0]
    p[west] = np.c_[np.full(west.sum(), -r), y[west], u[west] - WALL]
    normal[west] = [1, 0, 0]
    a = (u[~w] - wall_len) / r  # 0..pi from east springline to west
    p[~w] = np.c_[r * np.cos(a), y[~w], WALL + r * np.sin(a)]
    normal[~w] = -np.c_[np.cos(a), np.zeros_like(a), np.sin(a)]
    p += rng.normal(0, 0.004, p.shape)  # scanner noise
    return p, normal


def _square(centre, normal, half: float) -> list[list[float]]:
    n = unit(np.asarray(normal, float))
    a = unit(np.cross(n, [0, 0, 1.0] if abs(n[2]) < 0.9 else [1.0, 0, 0]))
    b = np.cross(n, a)
    return [(centre + half * (sa * a + sb * b)).tolist() for sa, sb in ((1, 1), (-1, 1), (-1, -1), (1, -1))]


def sample_result(n_points: int = 30_000, seed: int = 0, offset=OFFSET) -> Result:
    """The sample drive as a Result with points (input frame = local + offset)."""
    rng = np.random.default_rng(seed)
    off = np.asarray(offset, dtype=np.float64)
    xyz, normals = _surface_points(n_points, rng)
    sets, planes = [], []
    for i, (dip, dd) in enumerate(SETS):
        n = dip_dd_to_normal(dip, dd)
        sets.append(JointSet(id=i, dip_deg=dip, dip_direction_deg=dd, normal=n.tolist(), fisher_k=50.0,
                             alpha95_deg=2.0, point_count=0, plane_count=0))
    # (set, centre local, half size): bedding above the north half of the back, a steep
    # plane behind the east wall, a set-2 plane behind the west wall
    specs = [(0, (0.0, 2.0, 5.6), 1.5), (0, (0.5, 9.0, 6.2), 1.2), (1, (3.3, 6.0, 1.4), 1.2),
             (2, (-3.2, 4.0, 1.5), 1.3), (2, (-2.9, 9.5, 3.8), 1.0)]
    set_id = np.full(n_points, -1, np.int32)
    plane_id = np.full(n_points, -1, np.int32)
    for pid, (sid, c, half) in enumerate(specs):
        c = np.asarray(c)
        n = np.asarray(sets[sid].normal)
        dip, dd = normal_to_dip_dd(n)
        planes.append(Plane(id=pid, set_id=sid, centroid=(c + off).tolist(), normal=n.tolist(),
                            dip_deg=float(dip), dip_direction_deg=float(dd), point_count=0,
                            area_m2=(2 * half) ** 2, outline=(np.asarray(_square(c, n, half)) + off).tolist()))
        # surface points facing the plane's strike region get its labels (a rough trace)
        near = (np.abs(xyz[:, 1] - c[1]) < half) & (np.linalg.norm(xyz[:, [0, 2]] - c[[0, 2]], axis=1) < 1.6)
        set_id[near], plane_id[near] = sid, pid
        sets[sid].plane_count += 1
        sets[sid].point_count += int(near.sum())
    bolts = []
    back = [(0.0, y) for y in (1.5, 4.5, 7.5, 10.5)] + [(1.2, 6.0)]
    for k, (x, y) in enumerate(back):
        z = WALL + np.sqrt((WIDTH / 2) ** 2 - x * x)
        axis = unit(np.array([0.03 * k - 0.05, 0.02, 1.0]))  # near vertical, into the back
        surf_n = -unit(np.array([x, 0.0, z - WALL]))
        bolts.append(make_bolt(k, np.array([x, y, z]) + off, axis, 0.12 + 0.02 * k,
                               surface_normal=surf_n, status="asBuilt"))
    bolts.append(make_bolt(len(bolts), np.array([WIDTH / 2, 6.0, 1.5]) + off, [1.0, 0.0, 0.05], 0.2,
                           surface_normal=[-1.0, 0, 0], status="asBuilt"))
    # a few bar points per bolt, labelled with its id
    bxyz, bid = [], []
    for b in bolts:
        t = rng.uniform(0, b.exposed_length_m, 12)
        bxyz.append(np.asarray(b.collar) - off - np.outer(t, b.axis))
        bid += [b.id] * 12
    xyz = np.vstack([xyz, *bxyz])
    m = len(bid)
    set_id = np.r_[set_id, np.full(m, -1, np.int32)]
    plane_id = np.r_[plane_id, np.full(m, -1, np.int32)]
    bolt_id = np.r_[np.full(n_points, -1, np.int32), np.asarray(bid, np.int32)]
    intensity = rng.uniform(0.2, 0.9, len(xyz)).astype(np.float32)
    normals = np.vstack([normals, np.zeros((m, 3))]).astype(np.float32)
    points = PointCloud(xyz=xyz + off, set_id=set_id, plane_id=plane_id, bolt_id=bolt_id,
                        intensity=intensity, normals=normals)
    info = InputInfo(path="sample", points_raw=len(xyz), points_processed=len(xyz),
                     frame_offset=off.tolist())
    return Result(input=info, sets=sets, planes=planes, bolts=bolts, points=points)
