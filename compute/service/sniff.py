"""Cheap checks that a stored scan is a point file of its format (reads only its head).

Catches garbage bytes, empty files and truncated binary PLY at upload/registration time,
so the client gets INVALID_ARGUMENT at once instead of a failed job later. The full read
(and its checks for non-finite values etc.) is the pipeline's read stage.
"""
from __future__ import annotations

import os
import re
from pathlib import Path

from compute.errors import InputError

FORMATS = {"ply": "ply", "pcd": "pcd", "xyz": "xyz", "txt": "xyz", "pts": "xyz", "csv": "xyz",
           "las": "las", "laz": "laz", "e57": "e57"}
EXTENSIONS = {"ply": "ply", "pcd": "pcd", "xyz": "xyz", "las": "las", "laz": "laz", "e57": "e57"}
_PLY_SIZES = {"char": 1, "int8": 1, "uchar": 1, "uint8": 1, "short": 2, "int16": 2, "ushort": 2,
              "uint16": 2, "int": 4, "int32": 4, "uint": 4, "uint32": 4, "float": 4, "float32": 4,
              "double": 8, "float64": 8}
_NUM = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")


def detect_format(file_name: str, fmt: str = "") -> str:
    """Canonical format name from an explicit ``fmt`` or the file extension."""
    key = (fmt or Path(file_name).suffix.lstrip(".")).lower()
    if key not in FORMATS:
        raise InputError(f"{file_name}: unsupported scan format {key or '(none)'!r} "
                         f"(supported: {', '.join(sorted(FORMATS))})")
    return FORMATS[key]


def probe(path: Path, fmt: str, name: str | None = None) -> None:
    """Raise InputError naming ``name`` when ``path`` is not a plausible ``fmt`` scan."""
    name = name or path.name
    size = os.path.getsize(path)
    if size == 0:
        raise InputError(f"{name}: empty scan (0 bytes)")
    with open(path, "rb") as f:
        head = f.read(65536)
    check = {"ply": _ply, "pcd": _pcd, "xyz": _xyz, "las": _las, "laz": _las, "e57": _e57}[fmt]
    check(head, size, name)


def _ply(head: bytes, size: int, name: str) -> None:
    if not head.startswith(b"ply"):
        raise InputError(f"{name}: not a PLY file (no 'ply' magic)")
    end = head.find(b"end_header")
    if end < 0:
        raise InputError(f"{name}: PLY header is truncated or longer than 64 KiB (no end_header)")
    body = head.index(b"\n", end) + 1 if b"\n" in head[end:] else len(head)
    fmt, elements = None, []
    for line in head[:end].decode("ascii", "replace").splitlines():
        w = line.split()
        if not w or w[0] in ("comment", "obj_info", "ply"):
            continue
        if w[0] == "format" and len(w) >= 2:
            fmt = w[1]
        elif w[0] == "element" and len(w) >= 3 and w[2].isdigit():
            elements.append([w[1], int(w[2]), 0, False])
        elif w[0] == "property" and elements:
            if w[1] == "list":
                elements[-1][3] = True
            elif w[1] in _PLY_SIZES:
                elements[-1][2] += _PLY_SIZES[w[1]]
            else:
                raise InputError(f"{name}: PLY property type {w[1]!r} is unknown")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputError(f"{name}: PLY format {fmt!r} is not ascii/binary_little_endian/binary_big_endian")
    vertex = next((e for e in elements if e[0] == "vertex"), None)
    if vertex is None:
        raise InputError(f"{name}: PLY file has no vertex element")
    if vertex[1] == 0:
        raise InputError(f"{name}: empty scan (PLY vertex count 0)")
    if fmt != "ascii" and not any(e[3] for e in elements[: elements.index(vertex) + 1]):
        before = sum(e[1] * e[2] for e in elements[: elements.index(vertex)])
        need = body + before + vertex[1] * vertex[2]
        if size < need:
            raise InputError(f"{name}: truncated PLY: {vertex[1]} vertices need {need} bytes, file has {size}")
    elif fmt == "ascii" and not head[body:].strip():
        raise InputError(f"{name}: PLY file has a header but no vertex data")


def _pcd(head: bytes, size: int, name: str) -> None:
    text = head.decode("ascii", "replace")
    m = re.search(r"^POINTS\s+(\d+)", text, re.M)
    if not re.search(r"^FIELDS\s", text, re.M) or m is None:
        raise InputError(f"{name}: not a PCD file (no FIELDS/POINTS header)")
    if int(m.group(1)) == 0:
        raise InputError(f"{name}: empty scan (PCD POINTS 0)")


def _xyz(head: bytes, size: int, name: str) -> None:
    if b"\0" in head:
        raise InputError(f"{name}: not an x y z text file (binary data)")
    lines = head.decode("utf-8", "replace").splitlines()
    for line in lines[:-1] if len(head) == 65536 else lines:
        w = line.replace(",", " ").split()
        if not w or w[0].startswith(("#", "//")):
            continue
        if len(w) >= 3 and all(_NUM.match(x) for x in w[:3]):
            return
        raise InputError(f"{name}: not an x y z text file (first data line {line[:60]!r})")
    raise InputError(f"{name}: empty scan (no x y z lines)")


def _las(head: bytes, size: int, name: str) -> None:
    if not head.startswith(b"LASF") or size < 227:
        raise InputError(f"{name}: not a LAS/LAZ file (no 'LASF' signature)")


def _e57(head: bytes, size: int, name: str) -> None:
    if not head.startswith(b"ASTM-E57"):
        raise InputError(f"{name}: not an E57 file (no 'ASTM-E57' signature)")
