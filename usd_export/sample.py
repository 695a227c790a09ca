"""A synthetic, self-consistent ``Result`` (sets, planes, bolts, assessment, cloud) at
mine-grid coordinates, for the USD tests, ``check_consumers`` and the size benchmark.

It is *not* a pipeline output: geometry is generated directly (planes as irregular
polygons in a drive-shaped box, bolts on the back and walls, points on the planes and
bars), so the exporters can be exercised before, and independently of, the pipeline.
"""
from __future__ import annotations

import numpy as np

from compute.assessment import assess_result
from compute.config import AssessmentConfig
from compute.model import Bolt, InputInfo, JointSet, Plane, PointCloud, Result
from compute.orientation import dip_dd_to_normal, line_trend_plunge, normal_to_dip_dd, unit, upward

from usd_export.geometry import plane_basis

PAPER_FABRIC = [(68, 114), (75, 235), (70, 315), (62, 276), (35, 112), (66, 58)]
MINE_ORIGIN = (402310.0, 7005120.0, -1240.0)


def _polygon(rng, centroid, normal, radius, n):
    """Irregular star-shaped (simple, possibly concave) polygon (n, 3) on a plane."""
    u, w = plane_basis(normal)
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    r = radius * rng.uniform(0.55, 1.0, n)
    return centroid + np.outer(r * np.cos(ang), u) + np.outer(r * np.sin(ang), w)


def _area(outline, normal):
    u, w = plane_basis(normal)
    c = outline - outline.mean(axis=0)
    x, y = c @ u, c @ w
    return float(0.5 * abs(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y)))


def sample_result(n_points: int = 2000, n_planes: int = 12, n_bolts: int = 8, seed: int = 0,
                  origin=MINE_ORIGIN, with_points: bool = True) -> Result:
    """Build a Result: len(PAPER_FABRIC) sets, ``n_planes`` planes, ``n_bolts`` bolts
    (bolt 0 points straight up, bolt 1 straight down: the quaternion edge cases) and a
    PointCloud of ``n_points`` points, all in the input frame near ``origin``."""
    rng = np.random.default_rng(seed)
    origin = np.asarray(origin, dtype=np.float64)
    offset = np.floor((origin - 50.0) / 100.0) * 100.0
    length = 40.0
    sets = []
    for i, (dip, dd) in enumerate(PAPER_FABRIC):
        n = dip_dd_to_normal(dip, dd)
        sets.append(JointSet(id=i, dip_deg=float(dip), dip_direction_deg=float(dd), normal=n.tolist(),
                             fisher_k=float(rng.uniform(20, 90)), alpha95_deg=float(rng.uniform(0.5, 3)),
                             point_count=0, plane_count=0, spacing_m=float(rng.uniform(0.3, 1.5)),
                             persistence_m=float(rng.uniform(1, 4))))
    bolts = []
    for bid in range(n_bolts):
        if bid == 0:
            axis = np.array([0.0, 0.0, 1.0])
        elif bid == 1:
            axis = np.array([0.0, 0.0, -1.0])
        elif bid % 4 == 3:  # a wall bolt
            axis = unit([rng.normal(0, 0.2), rng.choice([-1.0, 1.0]), rng.normal(0, 0.2)])
        else:
            axis = unit([rng.normal(0, 0.3), rng.normal(0, 0.3), 1.0])
        collar = origin + [length * (bid + 0.5) / max(n_bolts, 1), rng.uniform(-1.5, 1.5), 4.6]
        exposed = float(rng.uniform(0.05, 0.25))
        head = collar - axis * exposed
        trend, plunge = line_trend_plunge(axis)
        bolts.append(Bolt(id=bid, centroid=(0.5 * (head + collar)).tolist(), head=head.tolist(),
                          collar=collar.tolist(), axis=axis.tolist(), exposed_length_m=exposed,
                          roof_deviation_deg=None if bid == 2 else float(rng.uniform(0, 40)),
                          trend_deg=float(trend), plunge_deg=float(plunge),
                          point_count=int(rng.integers(5, 60)), score=float(rng.uniform(0.5, 1)),
                          length_m=2.4 if bid % 2 else None,
                          confidence=None if bid == 3 else 0.7 + 0.3 * (bid % 5) / 4))
    planes = []
    for pid in range(n_planes):
        s = sets[pid % len(sets)]
        normal = unit(np.asarray(s.normal) + rng.normal(0, 0.05, 3))
        normal = upward(normal)
        dip, dd = normal_to_dip_dd(normal)
        if bolts and pid % 3 != 2:  # most planes cut a bar, so the crossing test has work
            b = bolts[pid % len(bolts)]
            c = np.asarray(b.collar) + np.asarray(b.axis) * rng.uniform(0.3, 2.0)
        else:
            c = origin + [rng.uniform(0, length), rng.uniform(-2.0, 2.0), rng.uniform(4.8, 6.5)]
        outline = _polygon(rng, c, normal, rng.uniform(0.4, 1.5), int(rng.integers(5, 14)))
        planes.append(Plane(id=pid, set_id=s.id, centroid=outline.mean(axis=0).tolist(),
                            normal=normal.tolist(), dip_deg=float(dip), dip_direction_deg=float(dd),
                            point_count=0, area_m2=_area(outline, normal), outline=outline.tolist()))
        s.plane_count += 1
    result = Result(input=InputInfo(path="synthetic://usd_export.sample", points_raw=n_points * 20,
                                    points_processed=n_points, frame_offset=offset.tolist(), format="synthetic",
                                    point_spacing_m=0.012, support_radius_m=0.058),
                    sets=sets, planes=planes, bolts=bolts,
                    timings_s={"read": 0.5, "total": 1.0}, messages=["synthetic result for USD export"])
    assess_result(result, AssessmentConfig(cone_half_angle_deg=35.0))  # the real cone/crossing tests
    if with_points:
        result.points = _points(rng, result, n_points)
        result.input.points_processed = len(result.points)
    return result


def _points(rng, result: Result, n: int) -> PointCloud:
    """Points on the planes (labelled), on the bars (labelled) and unassigned rock."""
    planes, bolts = result.planes or [], result.bolts or []
    n_bolt = min(n // 10, 30 * len(bolts))
    n_plane = (n - n_bolt) * 2 // 3 if planes else 0
    n_free = n - n_bolt - n_plane
    xyz, sid, pid, bid, nrm = [], [], [], [], []
    if n_plane:
        which = rng.integers(0, len(planes), n_plane)
        cent = np.array([p.centroid for p in planes])[which]
        nor = np.array([p.normal for p in planes])[which]
        rad = np.sqrt(np.array([p.area_m2 for p in planes]) / np.pi)[which] * 0.6
        ref = np.where(np.abs(nor[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
        u = unit(np.cross(nor, ref))
        w = np.cross(nor, u)
        a, r = rng.uniform(0, 2 * np.pi, n_plane), rad * np.sqrt(rng.uniform(0, 1, n_plane))
        xyz.append(cent + u * (r * np.cos(a))[:, None] + w * (r * np.sin(a))[:, None])
        pid.append(which)
        sid.append(np.array([p.set_id for p in planes])[which])
        bid.append(np.full(n_plane, -1))
        nrm.append(nor)
    if n_bolt:
        which = rng.integers(0, len(bolts), n_bolt)
        head = np.array([b.head for b in bolts])[which]
        collar = np.array([b.collar for b in bolts])[which]
        xyz.append(head + (collar - head) * rng.uniform(0, 1, (n_bolt, 1)))
        bid.append(np.array([b.id for b in bolts])[which])
        pid.append(np.full(n_bolt, -1))
        sid.append(np.full(n_bolt, -1))
        nrm.append(np.tile([0.0, 0.0, 1.0], (n_bolt, 1)))
    if n_free:
        lo = np.min([p.centroid for p in planes], axis=0) if planes else np.asarray(result.input.frame_offset)
        xyz.append(lo + rng.uniform([0, 0, 0], [40, 5, 4], (n_free, 3)))
        for lst in (sid, pid, bid):
            lst.append(np.full(n_free, -1))
        nrm.append(np.tile([0.0, 0.0, 1.0], (n_free, 1)))
    return PointCloud(xyz=np.concatenate(xyz).astype(np.float64),
                      set_id=np.concatenate(sid).astype(np.int32), plane_id=np.concatenate(pid).astype(np.int32),
                      bolt_id=np.concatenate(bid).astype(np.int32),
                      intensity=rng.uniform(0, 1, n).astype(np.float32),
                      normals=np.concatenate(nrm).astype(np.float32))
