"""The one result model. JSON (results.json), gRPC messages, USD stages and the viewer
all read and write these dataclasses; see docs/results.md for the public contract.

All coordinates are in the *input frame* (e.g. mine grid, metres, float64). Consumers
that need float32 subtract ``InputInfo.frame_offset`` themselves.
"""
from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

SCHEMA = "rocksupport.results/1"
GT_SCHEMA = "rocksupport.groundtruth/1"

Vec3 = list[float]


def _clean(obj: Any) -> Any:
    """Convert numpy scalars/arrays inside dataclass dicts to plain JSON types."""
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items() if v is not None}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()  # np.float64 is a float too: fall through to the finiteness check
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _from_dict(cls, d: dict):
    """Build dataclass ``cls`` from a dict, ignoring unknown keys (forward compatible).

    JSON leaves out None values, so an absent optional field (annotated ``... | None``)
    reads back as None; any other absent required field is a ValueError naming it.
    """
    if not isinstance(d, dict):
        raise ValueError(f"{cls.__name__}: expected an object, got {type(d).__name__}")
    fields = dataclasses.fields(cls)
    kw = {f.name: d[f.name] for f in fields if f.name in d}
    missing = []
    for f in fields:
        if f.name in kw or f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING:
            continue
        if "None" in str(f.type):
            kw[f.name] = None
        else:
            missing.append(f.name)
    if missing:
        raise ValueError(f"{cls.__name__}: missing field(s) {', '.join(missing)}")
    return cls(**kw)


def _read_json(path: str | Path, name: str, what: str) -> tuple[Path, dict]:
    """(file, parsed JSON) of ``path`` (a file, or a folder holding ``name``); ValueError
    naming the file and ``what`` it should hold when it cannot be read or parsed."""
    path = Path(path)
    if path.is_dir():
        path = path / name
    try:
        return path, json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: cannot read {what} ({e})") from None


@dataclass
class InputInfo:
    path: str
    points_raw: int
    points_processed: int | None = None
    frame_offset: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])  # added to local coords
    format: str | None = None
    point_spacing_m: float | None = None
    support_radius_m: float | None = None


@dataclass
class JointSet:
    id: int
    dip_deg: float
    dip_direction_deg: float
    normal: Vec3  # upward unit normal (set pole is its opposite, lower hemisphere)
    fisher_k: float
    alpha95_deg: float
    point_count: int
    plane_count: int = 0
    spacing_m: float | None = None  # normal spacing between its planes along the pole
    persistence_m: float | None = None  # typical plane extent
    plane_fisher_k: float | None = None  # Fisher K of its planes' normals (one per plane)
    plane_alpha95_deg: float | None = None  # alpha95 of the mean from its planes, deg


@dataclass
class Plane:
    id: int
    set_id: int
    centroid: Vec3
    normal: Vec3  # upward unit normal
    dip_deg: float
    dip_direction_deg: float
    point_count: int
    area_m2: float
    outline: list[Vec3]  # closed polygon on the plane (first vertex not repeated)


@dataclass
class Bolt:
    id: int
    centroid: Vec3
    head: Vec3  # exposed end
    collar: Vec3  # where the bar enters the rock
    axis: Vec3  # unit, collar -> into rock
    exposed_length_m: float
    roof_deviation_deg: float | None
    trend_deg: float  # of the downward-pointing sense of the axis
    plunge_deg: float
    point_count: int = 0
    score: float = 1.0
    length_m: float | None = None  # total bar length if known (proposals); else assessment default
    status: str = "asBuilt"  # asBuilt | proposed | removed
    crossed_plane_ids: list[int] = field(default_factory=list)
    crossed_set_ids: list[int] = field(default_factory=list)
    inside_cone_set_ids: list[int] = field(default_factory=list)
    confidence: float | None = None  # verifier's bolt probability (0-1); None: no verifier decided


@dataclass
class Crossing:
    bolt_id: int
    plane_id: int
    set_id: int
    beta_deg: float  # bolt-joint angle, 90 - psi
    depth_m: float  # along the bar from the collar
    point: Vec3


@dataclass
class Assessment:
    cone_half_angle_deg: float
    bolt_length_m: float
    persistence_margin_m: float
    bolts_outside_all_cones: list[int]
    unsupported_set_ids: list[int]
    per_set_bolt_count: dict[str, int]  # set id (as string, JSON keys) -> bolts inside its cone
    crossings: list[Crossing] = field(default_factory=list)
    per_set_crossing_count: dict[str, int] = field(default_factory=dict)


@dataclass
class PointCloud:
    """The processed cloud as written to ``points.ply``. N points, input frame.

    xyz: (N, 3) float64; set_id, plane_id, bolt_id: (N,) int32 (-1 = none);
    intensity: (N,) float32 or None; normals: (N, 3) float32 unit or None.
    """

    xyz: np.ndarray
    set_id: np.ndarray
    plane_id: np.ndarray
    bolt_id: np.ndarray
    intensity: np.ndarray | None = None
    normals: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.xyz)

    def save(self, path: str | Path) -> None:
        from compute.plyio import write_ply

        cols = {"x": self.xyz[:, 0], "y": self.xyz[:, 1], "z": self.xyz[:, 2]}
        cols = {k: np.asarray(v, dtype=np.float64) for k, v in cols.items()}
        if self.intensity is not None:
            cols["intensity"] = np.asarray(self.intensity, dtype=np.float32)
        if self.normals is not None:
            for i, k in enumerate(("nx", "ny", "nz")):
                cols[k] = np.asarray(self.normals[:, i], dtype=np.float32)
        for k in ("set_id", "plane_id", "bolt_id"):
            cols[k] = np.asarray(getattr(self, k), dtype=np.int32)
        write_ply(path, cols)

    @classmethod
    def load(cls, path: str | Path) -> "PointCloud":
        from compute.plyio import read_ply

        c = read_ply(path)
        for k in ("x", "y", "z", "set_id", "plane_id", "bolt_id"):
            if k not in c:
                raise ValueError(f"{path}: points.ply has no {k!r} property")
        xyz = np.stack([c["x"], c["y"], c["z"]], axis=1).astype(np.float64)
        normals = None
        if all(k in c for k in ("nx", "ny", "nz")):
            normals = np.stack([c["nx"], c["ny"], c["nz"]], axis=1).astype(np.float32)
        return cls(
            xyz=xyz,
            set_id=c["set_id"].astype(np.int32),
            plane_id=c["plane_id"].astype(np.int32),
            bolt_id=c["bolt_id"].astype(np.int32),
            intensity=c["intensity"].astype(np.float32) if "intensity" in c else None,
            normals=normals,
        )


@dataclass
class Result:
    input: InputInfo
    sets: list[JointSet] | None = None
    planes: list[Plane] | None = None
    bolts: list[Bolt] | None = None
    assessment: Assessment | None = None
    timings_s: dict[str, float] = field(default_factory=dict)
    schema: str = SCHEMA
    messages: list[str] = field(default_factory=list)  # human-readable notes (e.g. "no planar rock")
    points: PointCloud | None = field(default=None, repr=False)  # not in JSON: points.ply

    # ---- JSON -------------------------------------------------------------------------
    def to_dict(self) -> dict:
        pts, self.points = self.points, None
        try:
            d = dataclasses.asdict(self)
        finally:
            self.points = pts
        d.pop("points", None)
        d = {"schema": d.pop("schema"), **d}
        return _clean(d)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1)

    @classmethod
    def from_dict(cls, d: dict) -> "Result":
        schema = d.get("schema")
        if schema != SCHEMA:
            raise ValueError(f"results: unsupported schema {schema!r}, expected {SCHEMA!r}")
        a = d.get("assessment")
        assessment = None
        if a is not None:
            a = dict(a)
            a["crossings"] = [_from_dict(Crossing, c) for c in a.get("crossings", [])]
            assessment = _from_dict(Assessment, a)
        opt = lambda key, c: None if d.get(key) is None else [_from_dict(c, x) for x in d[key]]  # noqa: E731
        return cls(
            input=_from_dict(InputInfo, d.get("input")),
            sets=opt("sets", JointSet),
            planes=opt("planes", Plane),
            bolts=opt("bolts", Bolt),
            assessment=assessment,
            timings_s=dict(d.get("timings_s", {})),
            messages=list(d.get("messages", [])),
        )

    @classmethod
    def load(cls, path: str | Path, with_points: bool = False) -> "Result":
        """Read results.json (a folder or the file); ``with_points`` also reads points.ply."""
        path, d = _read_json(path, "results.json", "results")
        try:
            r = cls.from_dict(d)
        except (ValueError, TypeError, AttributeError) as e:
            raise ValueError(f"{path}: {e}") from None
        if with_points:
            r.points = PointCloud.load(path.parent / "points.ply")
        return r

    def save(self, path: str | Path) -> None:
        from compute.atomic import atomic_write_text

        atomic_write_text(path, self.to_json())


# ---- ground truth written by the simulator (docs/ground-truth.md) -----------------------
@dataclass
class GTSet:
    id: int
    dip_deg: float  # orientation actually sampled (orientation-tensor mean of its facets)
    dip_direction_deg: float
    normal: Vec3
    kappa: float
    spacing_m: float
    persistence_m: float
    nominal_dip_deg: float | None = None
    nominal_dip_direction_deg: float | None = None


@dataclass
class GTFace:
    id: int  # plane id used in the per-point labels
    set_id: int
    centroid: Vec3
    normal: Vec3  # upward unit normal
    area_m2: float  # exposed area on the excavation surface
    extent_m: float  # largest dimension of the exposed face
    point_count: int = 0


@dataclass
class GTBolt:
    id: int
    head: Vec3  # exposed end of the bar
    collar: Vec3  # where the bar enters the rock
    tip: Vec3  # embedded end (collar + axis * (length - exposed))
    axis: Vec3  # unit, collar -> into rock
    exposed_length_m: float
    length_m: float
    diameter_m: float
    surface_normal: Vec3  # excavation normal at the collar (into the drive)
    deviation_deg: float
    location: str  # back | wall | face
    raw_point_count: int = 0  # bar points (plate and nut excluded)
    plate_point_count: int = 0
    plate_center: Vec3 | None = None  # centre of the bearing plate's seat (simulator)
    plate_normal: Vec3 | None = None  # unit, from the rock towards the drive
    plate_radius_m: float | None = None
    plate_kind: str | None = None  # domed | bent


@dataclass
class GroundTruth:
    seed: int
    frame_offset: Vec3
    sets: list[GTSet]
    faces: list[GTFace]
    bolts: list[GTBolt]
    drive: dict[str, Any] = field(default_factory=dict)  # width, height, length, trend, ...
    distractors: list[dict[str, Any]] = field(default_factory=list)
    stats: dict[str, Any] = field(default_factory=dict)  # point counts, timing
    schema: str = GT_SCHEMA

    def to_json(self) -> str:
        return json.dumps(_clean(dataclasses.asdict(self)), indent=1)

    @classmethod
    def load(cls, path: str | Path) -> "GroundTruth":
        path, d = _read_json(path, "gt.json", "ground truth")
        if d.get("schema") != GT_SCHEMA:
            raise ValueError(f"{path}: unsupported ground-truth schema {d.get('schema')!r}")
        return cls(
            seed=d["seed"],
            frame_offset=d["frame_offset"],
            sets=[_from_dict(GTSet, x) for x in d["sets"]],
            faces=[_from_dict(GTFace, x) for x in d["faces"]],
            bolts=[_from_dict(GTBolt, x) for x in d["bolts"]],
            drive=d.get("drive", {}),
            distractors=d.get("distractors", []),
            stats=d.get("stats", {}),
        )


# Per-point class labels in the simulator's labels file
CLASS_NAMES = ("rock", "floor", "shotcrete", "bolt", "plate_nut", "distractor", "face")
CLASS_ID = {n: i for i, n in enumerate(CLASS_NAMES)}
