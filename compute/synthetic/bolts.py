"""Rock bolts: pattern layout on the back and walls, bar / plate / nut meshes, ground truth.

Each bolt: a 22 mm bar whose axis deviates 0-40 deg from the excavation normal, the collar
where the axis meets the rock surface (found by ray casting the rock mesh), 5-25 cm
exposed beyond the collar, a 150 mm domed or bent plate seated on the rock with a small
gap and tilt, and a hex nut. Ground truth per bolt in ``compute.model.GTBolt``.
"""
from __future__ import annotations

import numpy as np

from compute.model import GTBolt
from compute.orientation import plane_basis, unit
from compute.synthetic.drive import DriveFrame, Profile
from compute.synthetic.mesh import Part, cylinder, tube

BAR_D = 0.022
PLATE_R = 0.075
REFLECT_STEEL = 0.35
NUT_H = 0.02  # M22 hex nut height


def layout(rng, cfg, prof: Profile) -> list[tuple[float, float]]:
    """(s, t) positions of the bolts: rings along the drive, missing and extra bolts."""
    s_from, s_to = cfg.bolted_range()
    along, across = cfg.bolt_spacing_m
    t_crown = prof.wall_len + prof.arc_len / 2
    t_lo = prof.wall_len + 0.25 if not cfg.wall_bolts else prof.wall_len - cfg.wall_bolt_reach_m
    t_hi = prof.total_len - (t_lo)
    out = []
    s = s_from
    k = 0
    while s <= s_to + 1e-9:
        stagger = 0.5 * across if k % 2 else 0.0
        n = int((t_crown - t_lo) / across) + 1
        ts = t_crown + stagger + across * np.arange(-n, n + 1)
        ts = ts[(ts >= t_lo) & (ts <= t_hi)]
        for t in ts:
            if rng.random() < cfg.missing_bolt_p:
                continue
            out.append((s + rng.normal(0, 0.08), t + rng.normal(0, 0.08)))
        if rng.random() < cfg.extra_bolt_p * len(ts):
            out.append((s + rng.uniform(-0.5, 0.5) * along, rng.uniform(t_lo, t_hi)))
        s += along * rng.uniform(0.92, 1.08)
        k += 1
    return out


def _deviation(rng, max_deg: float) -> float:
    if rng.random() < 0.15:
        return float(rng.uniform(min(20.0, max_deg), max_deg))
    return float(min(abs(rng.normal(0.0, 9.0)), max_deg))


def _rotate_away(n: np.ndarray, angle_deg: float, az: float) -> np.ndarray:
    e1, e2 = plane_basis(n)
    a = np.radians(angle_deg)
    return unit(np.cos(a) * n + np.sin(a) * (np.cos(az) * e1 + np.sin(az) * e2))


def plate_mesh(centre, normal, kind: str, h: float):
    """Plate of radius 75 mm bulging by ``h`` towards ``normal`` (domed or bent)."""
    e1, e2 = plane_basis(normal)
    rr = np.linspace(0, PLATE_R, 7)[1:]
    ang = np.linspace(0, 2 * np.pi, 28, endpoint=False)
    R, A = np.meshgrid(rr, ang, indexing="ij")
    X, Y = R * np.cos(A), R * np.sin(A)
    if kind == "domed":
        H = h * np.clip(1 - (R / 0.045) ** 2, 0, 1)
    else:  # bent along one axis
        H = h * np.clip(1 - np.abs(X) / PLATE_R, 0, 1)
    pts = centre + X[..., None] * e1 + Y[..., None] * e2 + H[..., None] * normal
    v = np.concatenate([[centre + h * normal], pts.reshape(-1, 3)])
    na = len(ang)
    tris = [np.stack([np.zeros(na, int), 1 + (np.arange(na) + 1) % na, 1 + np.arange(na)], 1)]
    for i in range(len(rr) - 1):
        a = 1 + i * na + np.arange(na)
        b = 1 + i * na + (np.arange(na) + 1) % na
        tris += [np.stack([a, b, a + na], 1), np.stack([b, b + na, a + na], 1)]
    return v, np.concatenate(tris).astype(np.int64)


def build_bolts(rng, cfg, frame: DriveFrame, prof: Profile, rock_caster) -> tuple[list[Part], list[GTBolt], list[dict]]:
    """Meshes and ground truth. ``rock_caster(origins, dirs) -> (t_hit, normal)`` (N,), (N,3)."""
    pos = layout(rng, cfg, prof)
    if not pos:
        return [], [], []
    s = np.array([p[0] for p in pos])
    t = np.array([p[1] for p in pos])
    v, z, nv, nz = prof.at(t)
    p_design = frame.to_scene(s, v, z)
    outward = frame.dir_to_scene(np.zeros_like(nv), nv, nz)
    # the design point moved well inside the drive, then cast outward to the rock surface
    t0, _ = rock_caster(p_design - 1.0 * outward, outward)
    parts, gts, extra = [], [], []
    for i in range(len(pos)):
        if not np.isfinite(t0[i]):
            continue
        dev = _deviation(rng, cfg.max_deviation_deg)
        axis = _rotate_away(outward[i], dev, rng.random() * 2 * np.pi)
        q = p_design[i] + (t0[i] - 1.0) * outward[i]  # surface point on the nominal ray
        exposed_nom = rng.uniform(0.07, 0.25)
        head0 = q - axis * 0.6
        th, nrm = rock_caster(head0[None], axis[None])
        if not np.isfinite(th[0]) or th[0] < 0.3:
            continue  # the line meets rock before it reaches the surface point; skip
        collar = head0 + th[0] * axis
        head = collar - axis * exposed_nom
        rock_n = unit(nrm[0])
        if rock_n @ axis > 0:
            rock_n = -rock_n  # towards the drive
        bid = len(gts)
        # plate: normal between the rock normal and the bar, tilted a little, small gap
        pn = unit(0.55 * rock_n - 0.45 * axis)
        pn = _rotate_away(pn, rng.uniform(0, 6), rng.random() * 2 * np.pi)
        gap = rng.uniform(0.0, 0.012)
        kind = "domed" if rng.random() < 0.7 else "bent"
        dome = rng.uniform(0.012, 0.022)
        pc = collar - axis * gap
        pv, pt = plate_mesh(pc, pn, kind, dome)
        nut0 = pc - axis * dome
        nut1 = nut0 - axis * NUT_H
        nv_, nt_ = tube(np.stack([nut0, nut1]), 0.018, n_around=6)
        bv, bt = cylinder(collar + axis * 0.05, head, BAR_D / 2, n_around=14)
        parts.append(Part.uniform(bv, bt, "bolt", REFLECT_STEEL, bolt_id=bid))
        parts.append(Part.uniform(np.concatenate([pv, nv_]), np.concatenate([pt, nt_ + len(pv)]),
                                  "plate_nut", 0.3, bolt_id=bid))
        loc = str(prof.location(np.array([t[i]]))[0])
        gts.append(GTBolt(
            id=bid, head=head.tolist(), collar=collar.tolist(),
            tip=(collar + axis * (cfg.bolt_length_m - exposed_nom)).tolist(), axis=axis.tolist(),
            exposed_length_m=float(exposed_nom), length_m=cfg.bolt_length_m, diameter_m=BAR_D,
            surface_normal=(-outward[i]).tolist(), deviation_deg=float(dev), location=loc))
        extra.append({"plate_center": pc.tolist(), "plate_normal": pn.tolist(),
                      "plate_radius_m": PLATE_R, "plate_kind": kind, "plate_bulge_m": dome,
                      "nut_end": nut1.tolist()})
    return parts, gts, extra
