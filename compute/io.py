"""Read scans (PLY, PCD, XYZ/TXT, LAS/LAZ, E57) in float64 and move them to a local frame.

``read_points(path)`` is the reusable reader: it returns the input-frame coordinates and
raises ``InputError`` naming the file and the problem for empty, truncated, non-finite,
unsupported or too-small scans. ``read_stage`` is the pipeline stage.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from compute.errors import InputError

MIN_POINTS = 100  # fewer points cannot give features, sets or bolts
FORMATS = {".ply": "ply", ".pcd": "pcd", ".xyz": "xyz", ".txt": "xyz", ".pts": "xyz",
           ".csv": "xyz", ".las": "las", ".laz": "laz", ".e57": "e57"}


def read_points(path: str | Path, min_points: int = MIN_POINTS
                ) -> tuple[np.ndarray, np.ndarray | None, str]:
    """Scan file -> (xyz (N, 3) float64 input frame, intensity (N,) float32 or None, format)."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if path.is_dir():
        raise InputError(f"{path}: is a folder, expected a scan file")
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise InputError(f"{path}: unsupported scan format {path.suffix!r} "
                         f"(supported: {', '.join(sorted(set(FORMATS)))})")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: empty file")
    reader = {"ply": _read_ply, "pcd": _read_pcd, "xyz": _read_xyz, "las": _read_las,
              "laz": _read_las, "e57": _read_e57}[fmt]
    try:
        xyz, inten = reader(path)
    except InputError:
        raise
    except (ValueError, OSError, KeyError, IndexError, EOFError) as e:
        raise InputError(f"{path}: cannot read {fmt.upper()} file ({e})") from None
    xyz = np.ascontiguousarray(xyz, dtype=np.float64)
    _validate(path, xyz, min_points)
    if inten is not None:
        inten = np.asarray(inten, dtype=np.float32)
        if not np.isfinite(inten).all():
            inten = np.nan_to_num(inten, nan=0.0, posinf=0.0, neginf=0.0)
    return xyz, inten, fmt


def _validate(path: Path, xyz: np.ndarray, min_points: int) -> None:
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise InputError(f"{path}: expected x y z columns, got an array of shape {xyz.shape}")
    n = len(xyz)
    if n == 0:
        raise InputError(f"{path}: the scan holds no points")
    if np.isfinite(xyz.sum()):  # fast path: a NaN or inf anywhere makes the sum non-finite
        bad = np.zeros(0, dtype=bool)
    else:
        bad = ~np.isfinite(xyz).all(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(f"{path}: {int(bad.sum())} of {n} points have non-finite coordinates "
                         f"(NaN/inf), first at point {i}: {xyz[i].tolist()}")
    if n < min_points:
        raise InputError(f"{path}: only {n} points; at least {min_points} are needed")


# ---- formats ---------------------------------------------------------------------------
def _read_ply(path: Path):
    from compute.plyio import PlyError, read_ply

    try:
        c = read_ply(path, mmap=True)  # the columns are copied below, the map dropped
    except PlyError as e:
        raise InputError(str(e)) from None
    missing = [k for k in ("x", "y", "z") if k not in c]
    if missing:
        raise InputError(f"{path}: PLY vertex element has no {'/'.join(missing)} property")
    xyz = np.empty((len(c["x"]), 3))
    for i, k in enumerate("xyz"):
        xyz[:, i] = c.pop(k)
    inten = next((c[k] for k in ("intensity", "scalar_intensity", "reflectance", "scalar_Intensity")
                  if k in c), None)
    # a copy, so that the file's record array (all columns) is freed
    return xyz, None if inten is None else np.array(inten, dtype=np.float32)


_PCD_TYPES = {("F", 4): "f4", ("F", 8): "f8", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4",
              ("I", 8): "i8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8"}


def _read_pcd(path: Path):
    hdr: dict[str, list[str]] = {}
    with open(path, "rb") as f:
        while True:
            line = f.readline()
            if not line:
                raise InputError(f"{path}: truncated PCD header (no DATA line)")
            words = line.decode("ascii", "replace").split()
            if not words or words[0].startswith("#"):
                continue
            hdr[words[0].upper()] = words[1:]
            if words[0].upper() == "DATA":
                break
        fields = hdr.get("FIELDS")
        if not fields:
            raise InputError(f"{path}: PCD header has no FIELDS")
        n = int(hdr.get("POINTS", [0])[0]) or int(hdr["WIDTH"][0]) * int(hdr.get("HEIGHT", [1])[0])
        sizes = [int(s) for s in hdr.get("SIZE", ["4"] * len(fields))]
        types = hdr.get("TYPE", ["F"] * len(fields))
        counts = [int(s) for s in hdr.get("COUNT", ["1"] * len(fields))]
        mode = hdr["DATA"][0].lower()
        names = []
        for k, cnt in zip(fields, counts):
            names += [k] if cnt == 1 else [f"{k}_{j}" for j in range(cnt)]
        if mode == "ascii":
            rows = np.loadtxt(f, dtype=np.float64, ndmin=2)
            if len(rows) < n:
                raise InputError(f"{path}: truncated: {len(rows)} of {n} points present")
            cols = {k: rows[:n, i] for i, k in enumerate(names)}
        elif mode == "binary":
            dt = []
            for k, s, t, cnt in zip(fields, sizes, types, counts):
                code = _PCD_TYPES.get((t.upper(), s))
                if code is None:
                    raise InputError(f"{path}: unsupported PCD field type {t}{s} for {k!r}")
                dt.append((k, "<" + code, (cnt,)) if cnt > 1 else (k, "<" + code))
            dtype = np.dtype(dt)
            buf = f.read(dtype.itemsize * n)
            if len(buf) < dtype.itemsize * n:
                raise InputError(f"{path}: truncated: {len(buf) // dtype.itemsize} of {n} points present")
            rec = np.frombuffer(buf, dtype=dtype)
            cols = {k: rec[k] for k in fields}
        else:
            raise InputError(f"{path}: unsupported PCD DATA mode {mode!r} (ascii and binary are supported)")
    if not all(k in cols for k in "xyz"):
        raise InputError(f"{path}: PCD has no x/y/z fields (fields: {' '.join(fields)})")
    xyz = np.stack([cols[k].astype(np.float64) for k in "xyz"], axis=1)
    return xyz, cols.get("intensity")


def _file_line(msg: str, skip: int) -> str:
    """numpy.loadtxt's 'at row R' (0-based, after ``skip`` skipped lines) as the file's
    1-based line number, so the message points at the line an editor shows."""
    import re

    return re.sub(r"at row (\d+)", lambda m: f"at line {int(m.group(1)) + skip + 1}", msg).rstrip(".")


def _read_xyz(path: Path):
    """Text columns x y z [intensity or more], separated by spaces, tabs, commas or ';'."""
    with open(path, "r", errors="replace") as f:
        head = [f.readline() for _ in range(50)]
    skip = 0
    for line in head:
        w = line.replace(",", " ").replace(";", " ").split()
        try:
            [float(v) for v in w[:3]]
            if len(w) >= 3:
                break
        except ValueError:
            pass
        skip += 1
    else:
        raise InputError(f"{path}: no numeric x y z rows in the first 50 lines")
    first = head[skip] if skip < len(head) else ""
    delim = "," if "," in first else (";" if ";" in first else None)
    ncol = len(first.replace(",", " ").replace(";", " ").split())
    use = list(range(min(ncol, 4)))
    try:
        a = np.loadtxt(path, dtype=np.float64, delimiter=delim, skiprows=skip, usecols=use, ndmin=2)
    except ValueError as e:
        raise InputError(f"{path}: malformed text rows ({_file_line(str(e), skip)})") from None
    return a[:, :3], (a[:, 3] if a.shape[1] > 3 else None)


def _read_las(path: Path):
    import laspy

    try:
        las = laspy.read(path)
    except Exception as e:  # laspy raises its own LaspyException and others
        raise InputError(f"{path}: cannot read LAS/LAZ file ({e})") from None
    xyz = np.stack([np.asarray(las.x, dtype=np.float64), np.asarray(las.y, dtype=np.float64),
                    np.asarray(las.z, dtype=np.float64)], axis=1)
    inten = np.asarray(las.intensity, dtype=np.float32) if "intensity" in las.point_format.dimension_names else None
    return xyz, inten


def _read_e57(path: Path):
    import pye57

    try:
        e = pye57.E57(str(path))
        parts, inten = [], []
        for i in range(e.scan_count):
            d = e.read_scan(i, ignore_missing_fields=True, intensity=True, transform=True)
            p = np.stack([d["cartesianX"], d["cartesianY"], d["cartesianZ"]], axis=1).astype(np.float64)
            parts.append(p)
            inten.append(d.get("intensity"))
    except Exception as e_:  # libe57 raises its own exception types, with a debug dump after line 1
        first = (str(e_).strip().splitlines() or [type(e_).__name__])[0]
        raise InputError(f"{path}: cannot read E57 file ({first})") from None
    if not parts:
        raise InputError(f"{path}: the E57 file holds no scans")
    xyz = np.concatenate(parts)
    it = None if any(x is None for x in inten) else np.concatenate(inten).astype(np.float32)
    return xyz, it


# ---- the stage ---------------------------------------------------------------------------
def local_origin(xyz: np.ndarray, round_m: float) -> np.ndarray:
    """Local-frame origin: the per-axis minimum rounded down to ``round_m`` (3,) float64.
    xyz (N, 3), N > 0; a large contiguous cloud takes one parallel numba pass
    (``neighbours.grid_dims``: 20 M points ~0.2 s against ~1.6 s for ``min(axis=0)``)."""
    from compute.neighbours import grid_dims

    lo, _ = grid_dims(xyz, 1.0, parallel=len(xyz) >= 1_000_000)
    return np.floor(lo / round_m) * round_m


def read_stage(ctx, cfg) -> None:
    """Fill ctx.raw_xyz (local frame), raw_intensity, offset, fmt and result.input."""
    from compute.config import ReadConfig

    cfg = cfg or ReadConfig()
    ctx.progress("read", 0.05, f"reading {ctx.scan_path.name}")
    xyz, inten, fmt = read_points(ctx.scan_path, min_points=getattr(cfg, "min_points", MIN_POINTS))
    if len(xyz) > cfg.max_points:
        raise InputError(f"{ctx.scan_path}: {len(xyz)} points exceed read.max_points={cfg.max_points}")
    ctx.offset = local_origin(xyz, cfg.origin_round_m)
    xyz -= ctx.offset  # in place: no second copy of a 20 M-point array
    ctx.raw_xyz, ctx.raw_intensity, ctx.fmt = xyz, inten, fmt
    inp = ctx.result.input
    inp.points_raw = len(xyz)
    inp.frame_offset = ctx.offset.tolist()
    inp.format = fmt
