"""Minimal, fast PLY I/O for point tables (vertex element only).

``write_ply(path, columns)`` writes binary little-endian PLY atomically; ``read_ply(path)``
reads ascii / binary little / big endian vertex data into a dict of 1-D numpy arrays.
Other elements after ``vertex`` (e.g. faces) are ignored; elements before it are skipped
when they are binary with fixed-size properties.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from compute.atomic import atomic_path

_PLY_TO_NP = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_NP_TO_PLY = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int",
              "u4": "uint", "f4": "float", "f8": "double"}


class PlyError(ValueError):
    """A PLY file that cannot be read; the message names the file and the problem."""


def write_ply(path: str | Path, columns: dict[str, np.ndarray]) -> None:
    """Write 1-D arrays of equal length as a binary little-endian PLY vertex element."""
    names = list(columns)
    n = len(next(iter(columns.values()))) if names else 0
    dtype = []
    for k in names:
        a = np.asarray(columns[k])
        if a.shape != (n,):
            raise ValueError(f"write_ply: column {k!r} has shape {a.shape}, expected ({n},)")
        code = a.dtype.str[1:]
        if code not in _NP_TO_PLY:
            raise ValueError(f"write_ply: column {k!r} has unsupported dtype {a.dtype}")
        dtype.append((k, "<" + code))
    rec = np.empty(n, dtype=dtype)
    for k in names:
        rec[k] = columns[k]
    header = ["ply", "format binary_little_endian 1.0", "comment written by rocksupport",
              f"element vertex {n}"]
    header += [f"property {_NP_TO_PLY[dt[1:]]} {k}" for k, dt in dtype]
    header.append("end_header")
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(("\n".join(header) + "\n").encode("ascii"))
        f.write(rec.tobytes())


def read_ply(path: str | Path, mmap: bool = False) -> dict[str, np.ndarray]:
    """Read the vertex element of a PLY file -> {property name: (N,) array}.

    ``mmap`` (binary files): the columns are views of a copy-on-write memory map of the
    file instead of an array read from it, for a caller that copies the columns it needs
    at once (the scan reader: one pass over 20 M points instead of two); the map must not
    outlive the call if the file may be truncated meanwhile."""
    path = Path(path)
    with open(path, "rb") as f:
        first = f.readline()
        if first.strip() != b"ply":
            raise PlyError(f"{path}: not a PLY file (missing 'ply' magic)")
        fmt = None
        elements: list[tuple[str, int, list[tuple[str, str]]]] = []
        while True:
            line = f.readline()
            if not line:
                raise PlyError(f"{path}: truncated header (no end_header)")
            words = line.decode("ascii", "replace").split()
            if not words or words[0] in ("comment", "obj_info"):
                continue
            if words[0] == "format":
                fmt = words[1]
            elif words[0] == "element":
                elements.append((words[1], int(words[2]), []))
            elif words[0] == "property":
                if not elements:
                    raise PlyError(f"{path}: property before any element")
                if words[1] == "list":
                    elements[-1][2].append((words[-1], "list"))
                else:
                    t = _PLY_TO_NP.get(words[1])
                    if t is None:
                        raise PlyError(f"{path}: unsupported property type {words[1]!r}")
                    elements[-1][2].append((words[2], t))
            elif words[0] == "end_header":
                break
        if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
            raise PlyError(f"{path}: unsupported PLY format {fmt!r}")
        endian = ">" if fmt == "binary_big_endian" else "<"
        for name, count, props in elements:
            if name == "vertex":
                if any(t == "list" for _, t in props):
                    raise PlyError(f"{path}: list properties in the vertex element are not supported")
                dtype = np.dtype([(p, endian + t) for p, t in props])
                if fmt == "ascii":
                    rows = []
                    for i in range(count):
                        line = f.readline()
                        if not line:
                            raise PlyError(f"{path}: truncated: {i} of {count} vertices present")
                        rows.append(line.split()[: len(props)])
                    try:
                        arr = np.array(rows, dtype=np.float64).reshape(count, len(props))
                    except ValueError:
                        raise PlyError(f"{path}: malformed ascii vertex rows") from None
                    return {p: arr[:, i].astype(t) for i, (p, t) in enumerate(props)}
                have = (path.stat().st_size - f.tell()) // dtype.itemsize if dtype.itemsize else count
                if have < count:
                    raise PlyError(f"{path}: truncated: {max(have, 0)} of {count} vertices present")
                if count == 0:
                    return {p: np.zeros(0, dtype=np.dtype(t).newbyteorder("=")) for p, t in props}
                if mmap:  # copy-on-write: writable columns, the file never changes
                    rec = np.memmap(path, dtype=dtype, mode="c", offset=f.tell(), shape=(count,))
                else:
                    rec = np.fromfile(f, dtype=dtype, count=count)  # straight into the array
                # native-order columns are views of the one record array (no copy)
                return {p: rec[p] if rec[p].dtype.isnative else rec[p].astype(rec[p].dtype.newbyteorder("="))
                        for p, _ in props}
            if fmt == "ascii" or any(t == "list" for _, t in props):
                raise PlyError(f"{path}: element {name!r} before 'vertex' cannot be skipped")
            f.seek(np.dtype([(p, t) for p, t in props]).itemsize * count, 1)
        raise PlyError(f"{path}: no vertex element")
