"""``simulate(cfg) -> SimOutput`` and ``write_sim(out_dir, sim)``.

Build the labelled scene (rock tube, face, floor, bolts, distractors), ray-cast it from the
stations, label every return from the triangle it hit, derive the ground truth, and shift
everything to the input (mine-grid) frame.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from compute.model import CLASS_ID, GroundTruth
from compute.synthetic.config import SimConfig
from compute.synthetic.drive import DriveFrame, Profile


@dataclass
class SimOutput:
    """R returns in the input frame.

    xyz (R,3) float64; intensity (R,) float32; labels: class_id, set_id, plane_id, bolt_id,
    station_id, mixed (R,) int32 each; gt: GroundTruth. Extras for tests (not written):
    xyz_clean (R,3) noise-free hit (foreground hit for mixed pixels), range_fg/range_bg (R,),
    stations (S,3) input frame, scene (merged labelled mesh, scene frame), offset (3,).
    """

    xyz: np.ndarray
    intensity: np.ndarray
    labels: dict[str, np.ndarray]
    gt: GroundTruth
    xyz_clean: np.ndarray | None = None
    range_fg: np.ndarray | None = None
    range_bg: np.ndarray | None = None
    stations: np.ndarray | None = None
    scene: object = field(default=None, repr=False)
    offset: np.ndarray | None = None
    timings: dict[str, float] = field(default_factory=dict)  # seconds; not in gt.json


def _planes(rng, cfg, frame: DriveFrame, prof: Profile, s_max: float):
    from compute.synthetic.joints import generate_planes

    m = cfg.overbreak_max_m + 0.3
    lo_d = np.array([-0.5, -prof.width / 2 - m, prof.foot - 0.2])
    hi_d = np.array([s_max + 0.5, prof.width / 2 + m, prof.height + m])
    corners = frame.to_scene(*np.array([[a, b, c] for a in (lo_d[0], hi_d[0])
                                        for b in (lo_d[1], hi_d[1])
                                        for c in (lo_d[2], hi_d[2])]).T)

    def keep(cen, rad):
        s, v, z = frame.from_scene(cen)
        q = np.stack([s, v, z], 1)
        d = np.linalg.norm(np.clip(q, lo_d, hi_d) - q, axis=1)
        # also drop balls that stay inside the drive core, away from the shell
        core = (np.abs(v) + rad < prof.width / 2 - 0.2) & (z - rad > 0.3) & (z + rad < prof.wall_height)
        return (d <= rad) & ~core

    return generate_planes(rng, cfg.fabric, corners.min(0), corners.max(0), keep)


def _stations(rng, cfg, frame, caster) -> np.ndarray:
    n = cfg.stations
    s = cfg.length_m * (np.arange(n) + 0.5) / n + rng.uniform(-0.3, 0.3, n)
    s = np.clip(s, 0.8, cfg.length_m - 1.5)
    v = rng.uniform(-0.5, 0.5, n)
    top = frame.to_scene(s, v, np.full(n, 2.6))
    th, _, _ = caster.cast(top, np.tile([0, 0, -1.0], (n, 1)))
    th = np.where(np.isfinite(th), th, 2.6)
    return top - np.outer(th - 1.55, [0, 0, 1.0])  # instrument 1.55 m above the floor


def simulate(cfg: SimConfig) -> SimOutput:
    """Generate one scan with ground truth (deterministic for a given config)."""
    from compute.synthetic import bolts as bolts_mod
    from compute.synthetic import distractors as distr_mod
    from compute.synthetic.floor import build_floor
    from compute.synthetic.gtfaces import build_faces, build_sets, face_components
    from compute.synthetic.mesh import Scene
    from compute.synthetic.rock import build_face, build_tube
    from compute.synthetic.scanner import Caster, scan

    cfg = cfg.validated()
    t_start = time.perf_counter()
    timings = {}
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(cfg.seed).spawn(8)]
    frame = DriveFrame(cfg.trend_deg, cfg.grade)
    prof = Profile(cfg.width_m, cfg.height_m, cfg.wall_height_m)
    s_face = cfg.length_m
    s_max = s_face + cfg.overbreak_max_m + 0.15 if cfg.closed_face else cfg.length_m

    t0 = time.perf_counter()
    planes = _planes(rngs[0], cfg, frame, prof, s_max)
    timings["joints"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    rock = Scene()
    tube = build_tube(rngs[1], cfg, frame, prof, planes, s_max)
    rock.add(tube.part)
    if cfg.closed_face:
        rock.add(build_face(rngs[1], cfg, frame, prof, planes, s_face).part)
    floor, floor_info = build_floor(rngs[2], cfg, frame, prof, s_max)
    timings["rock_mesh"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    rock_m = rock.merged()
    scene = Scene([rock_m, floor])
    gt_bolts, bolt_extra, distractor_info = [], [], []
    if cfg.bolts or cfg.distractors:
        rc = Caster(rock_m.vertices, rock_m.triangles)
        cast = lambda o, d: (lambda r: (r[0].astype(np.float64), r[2]))(rc.cast(o, d))  # noqa: E731
    if cfg.bolts:
        parts, gt_bolts, bolt_extra = bolts_mod.build_bolts(rngs[3], cfg, frame, prof, cast)
        for p in parts:
            scene.add(p)
    if cfg.distractors:
        fc = Caster(floor.vertices, floor.triangles)
        fcast = lambda o, d: (lambda r: (r[0].astype(np.float64), r[2]))(fc.cast(o, d))  # noqa: E731
        collars = np.array([b.collar for b in gt_bolts]).reshape(-1, 3)
        parts, distractor_info = distr_mod.build_distractors(rngs[4], cfg, frame, prof, cast,
                                                             fcast, cfg.bolted_range(), collars)
        for p in parts:
            scene.add(p)
    merged = scene.merged()
    timings["objects"] = time.perf_counter() - t0

    # ground-truth faces: connected patches of triangles on one joint
    t0 = time.perf_counter()
    face_id = face_components(merged.vertices, merged.triangles, merged.plane_id)
    faces = build_faces(merged.vertices, merged.triangles, face_id, merged.plane_id, planes)
    sets = build_sets(cfg.fabric, faces)
    timings["ground_truth"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    caster = Caster(merged.vertices, merged.triangles)
    stations = _stations(rngs[5], cfg, frame, caster)
    ret = scan(rngs[6], cfg, merged, caster, stations)
    timings["scan"] = time.perf_counter() - t0

    tri = ret.triangle
    mixed = ret.mixed
    labels = {
        "class_id": merged.class_id[tri].astype(np.int32),
        "set_id": np.where(mixed, -1, merged.set_id[tri]).astype(np.int32),
        "plane_id": np.where(mixed, -1, face_id[tri]).astype(np.int32),
        "bolt_id": np.where(mixed, -1, merged.bolt_id[tri]).astype(np.int32),
        "distractor_id": np.where(mixed, -1, merged.object_id[tri]).astype(np.int32),
        "station_id": ret.station.astype(np.int32),
        "mixed": mixed.astype(np.int32),
    }
    # point counts into the ground truth
    pc = np.bincount(labels["plane_id"][labels["plane_id"] >= 0], minlength=len(faces))
    for f in faces:
        f.point_count = int(pc[f.id])
    nb = len(gt_bolts)
    bar = labels["class_id"] == CLASS_ID["bolt"]
    plate = labels["class_id"] == CLASS_ID["plate_nut"]
    bcount = np.bincount(labels["bolt_id"][bar & (labels["bolt_id"] >= 0)], minlength=nb)
    pcount = np.bincount(labels["bolt_id"][plate & (labels["bolt_id"] >= 0)], minlength=nb)
    off = np.asarray(cfg.offset, np.float64)
    for b, ex in zip(gt_bolts, bolt_extra):
        b.raw_point_count = int(bcount[b.id])
        b.plate_point_count = int(pcount[b.id])
        for k in ("head", "collar", "tip"):
            setattr(b, k, (np.asarray(getattr(b, k)) + off).tolist())
        ex["plate_center"] = (np.asarray(ex["plate_center"]) + off).tolist()
        ex["nut_end"] = (np.asarray(ex["nut_end"]) + off).tolist()
        for k, v in ex.items():
            if hasattr(b, k):
                setattr(b, k, v)
    for f in faces:
        f.centroid = (np.asarray(f.centroid) + off).tolist()
    dcount = np.bincount(labels["distractor_id"][labels["distractor_id"] >= 0],
                         minlength=len(distractor_info))
    for d in distractor_info:
        d["raw_point_count"] = int(dcount[d["id"]])
        for k in ("centre", "bbox_min", "bbox_max"):
            d[k] = (np.asarray(d[k]) + off).tolist()
    counts = {n: int((labels["class_id"] == i).sum()) for n, i in CLASS_ID.items()}
    gt = GroundTruth(
        seed=cfg.seed, frame_offset=off.tolist(), sets=sets, faces=faces, bolts=gt_bolts,
        drive={"length_m": cfg.length_m, "width_m": cfg.width_m, "height_m": cfg.height_m,
               "wall_height_m": cfg.wall_height_m, "trend_deg": cfg.trend_deg,
               "grade": cfg.grade, "closed_face": cfg.closed_face,
               "axis_start": (frame.to_scene(0.0, 0.0, 0.0) + off).tolist(),
               "axis_direction": frame.es.tolist(),
               "stations": (stations + off).tolist(), "floor": floor_info,
               "joints_generated": len(planes), "preset": cfg.name},
        distractors=distractor_info,
        stats={"points": int(len(tri)), "mixed_pixels": int(mixed.sum()),
               "class_counts": counts, "bolts": nb, "faces": len(faces),
               "triangles": int(len(merged.triangles)),
               "config": cfg.to_dict()},
    )
    timings["total"] = time.perf_counter() - t_start
    return SimOutput(timings=timings, xyz=ret.xyz + off, intensity=ret.intensity, labels=labels, gt=gt,
                     xyz_clean=ret.clean + off, range_fg=ret.range_fg, range_bg=ret.range_bg,
                     stations=stations + off, scene=merged, offset=off)


def write_sim(out_dir, sim: SimOutput) -> dict[str, Path]:
    """Write scan.ply, labels.ply and gt.json into ``out_dir`` (each atomically)."""
    from compute.atomic import atomic_write_text
    from compute.plyio import write_ply

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"scan": out / "scan.ply", "labels": out / "labels.ply", "gt": out / "gt.json"}
    x = sim.xyz
    write_ply(paths["scan"], {"x": x[:, 0], "y": x[:, 1], "z": x[:, 2],
                              "intensity": sim.intensity.astype(np.float32)})
    write_ply(paths["labels"], {k: sim.labels[k].astype(np.int32)
                                for k in ("class_id", "set_id", "plane_id", "bolt_id",
                                          "distractor_id", "station_id", "mixed")})
    atomic_write_text(paths["gt"], sim.gt.to_json())
    return paths
