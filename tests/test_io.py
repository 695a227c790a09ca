"""Scan readers: every format round-trips in float64; bad files give one clear InputError."""
import numpy as np
import pytest

from compute.errors import InputError
from compute.io import read_points
from compute.plyio import write_ply

OFFSET = np.array([402310.123456, 7005120.654321, -1240.5])


@pytest.fixture
def cloud():
    rng = np.random.default_rng(3)
    xyz = rng.uniform(0, 5, (500, 3)) + OFFSET
    return xyz, rng.uniform(0, 1, 500).astype(np.float32)


def test_ply_float64_and_intensity(tmp_path, cloud):
    xyz, it = cloud
    p = tmp_path / "s.ply"
    write_ply(p, {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2], "intensity": it})
    got, gi, fmt = read_points(p)
    assert fmt == "ply" and got.dtype == np.float64
    np.testing.assert_array_equal(got, xyz)
    np.testing.assert_allclose(gi, it)


@pytest.mark.parametrize("mode", ["ascii", "binary"])
def test_pcd(tmp_path, cloud, mode):
    xyz, it = cloud
    p = tmp_path / "s.pcd"
    head = ("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z intensity\nSIZE 8 8 8 4\nTYPE F F F F\n"
            f"COUNT 1 1 1 1\nWIDTH {len(xyz)}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(xyz)}\nDATA {mode}\n")
    if mode == "ascii":
        body = "\n".join(f"{a:.6f} {b:.6f} {c:.6f} {d:.6f}" for (a, b, c), d in zip(xyz, it)).encode()
    else:
        rec = np.empty(len(xyz), dtype=[("x", "<f8"), ("y", "<f8"), ("z", "<f8"), ("i", "<f4")])
        rec["x"], rec["y"], rec["z"], rec["i"] = xyz[:, 0], xyz[:, 1], xyz[:, 2], it
        body = rec.tobytes()
    p.write_bytes(head.encode() + body)
    got, gi, fmt = read_points(p)
    np.testing.assert_allclose(got, xyz, atol=1e-6)
    np.testing.assert_allclose(gi, it, atol=1e-6)


def test_xyz_text_with_header_and_commas(tmp_path, cloud):
    xyz, it = cloud
    p = tmp_path / "s.txt"
    rows = "\n".join(f"{a:.6f},{b:.6f},{c:.6f},{d:.4f},7" for (a, b, c), d in zip(xyz, it))
    p.write_text("x,y,z,intensity,extra\n" + rows + "\n")
    got, gi, fmt = read_points(p)
    assert fmt == "xyz"
    np.testing.assert_allclose(got, xyz, atol=1e-6)
    np.testing.assert_allclose(gi, it, atol=1e-4)


@pytest.mark.parametrize("ext", ["las", "laz"])
def test_las_laz(tmp_path, cloud, ext):
    import laspy

    xyz, _ = cloud
    h = laspy.LasHeader(point_format=3, version="1.2")
    h.offsets, h.scales = OFFSET, np.array([1e-4, 1e-4, 1e-4])
    las = laspy.LasData(h)
    las.x, las.y, las.z = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    las.intensity = np.arange(len(xyz), dtype=np.uint16)
    p = tmp_path / f"s.{ext}"
    las.write(p)
    got, gi, fmt = read_points(p)
    assert fmt == ext
    np.testing.assert_allclose(got, xyz, atol=1e-4)
    np.testing.assert_array_equal(gi, np.arange(len(xyz)))


def test_e57(tmp_path, cloud):
    import pye57

    xyz, it = cloud
    p = tmp_path / "s.e57"
    e = pye57.E57(str(p), mode="w")
    e.write_scan_raw({"cartesianX": xyz[:, 0], "cartesianY": xyz[:, 1], "cartesianZ": xyz[:, 2],
                      "intensity": it.astype(np.float64)})
    e.close()
    got, gi, fmt = read_points(p)
    np.testing.assert_allclose(got, xyz, atol=1e-6)
    assert gi is not None and len(gi) == len(xyz)


def _ply(tmp_path, xyz, name="s.ply"):
    p = tmp_path / name
    write_ply(p, {"x": xyz[:, 0], "y": xyz[:, 1], "z": xyz[:, 2]})
    return p


@pytest.mark.parametrize("case,match", [
    ("empty", "empty file"),
    ("zero", "no points"),
    ("ten", "only 10 points"),
    ("nan", "non-finite"),
    ("inf", "non-finite"),
    ("truncated", "truncated"),
    ("garbage", "not a PLY"),
    ("suffix", "unsupported scan format"),
    ("missing", "no such file"),
    ("pcd_trunc", "truncated"),
    ("e57_garbage", r"cannot read E57 file \(checksum mismatch[^\n]*\)$"),
])
def test_bad_inputs_are_clear_errors(tmp_path, cloud, case, match):
    xyz, _ = cloud
    if case == "empty":
        p = tmp_path / "s.ply"
        p.write_bytes(b"")
    elif case == "zero":
        p = _ply(tmp_path, xyz[:0])
    elif case == "ten":
        p = _ply(tmp_path, xyz[:10])
    elif case in ("nan", "inf"):
        bad = xyz.copy()
        bad[17, 1] = np.nan if case == "nan" else np.inf
        p = _ply(tmp_path, bad)
    elif case == "truncated":
        p = _ply(tmp_path, xyz)
        p.write_bytes(p.read_bytes()[:-100])
    elif case == "garbage":
        p = tmp_path / "s.ply"
        p.write_bytes(b"\x00\x01garbage" * 100)
    elif case == "suffix":
        p = tmp_path / "s.obj"
        p.write_text("v 1 2 3\n")
    elif case == "missing":
        p = tmp_path / "nothere.ply"
    elif case == "e57_garbage":  # libE57 appends a multi-line debug dump: only its first line is kept
        p = tmp_path / "s.e57"
        p.write_bytes(b"ASTM-E57" + b"\x01" * 2000)
    else:
        p = tmp_path / "s.pcd"
        p.write_bytes(b"FIELDS x y z\nSIZE 8 8 8\nTYPE F F F\nCOUNT 1 1 1\nPOINTS 500\nDATA binary\n" + b"\0" * 240)
    with pytest.raises(InputError, match=match) as e:
        read_points(p)
    assert str(p) in str(e.value)


def test_read_stage_local_frame(tmp_path, cloud):
    from compute.config import ReadConfig
    from compute.io import read_stage
    from compute.model import InputInfo, Result
    from compute.pipeline import Context

    xyz, _ = cloud
    p = _ply(tmp_path, xyz)
    ctx = Context(scan_path=p, out_dir=None, progress=lambda *a: None, cancel=lambda: False)
    ctx.result = Result(input=InputInfo(path=str(p), points_raw=0))
    read_stage(ctx, ReadConfig())
    assert ctx.offset.tolist() == [402300.0, 7005100.0, -1300.0]
    assert np.abs(ctx.raw_xyz).max() < 100
    np.testing.assert_allclose(ctx.to_input_frame(ctx.raw_xyz), xyz, rtol=0, atol=1e-9)
    assert ctx.result.input.points_raw == 500 and ctx.result.input.frame_offset == ctx.offset.tolist()


def test_ply_memory_map_reads_the_same_columns_and_leaves_the_file(tmp_path):
    from compute.plyio import read_ply, write_ply

    rng = np.random.default_rng(5)
    cols = {"x": rng.normal(size=1000) + 402310.0, "y": rng.normal(size=1000), "z": rng.normal(size=1000),
            "intensity": rng.random(1000).astype(np.float32), "label": rng.integers(0, 9, 1000).astype(np.int32)}
    path = tmp_path / "s.ply"
    write_ply(path, cols)
    before = path.read_bytes()
    mapped, read = read_ply(path, mmap=True), read_ply(path)
    for k, v in cols.items():
        assert np.array_equal(mapped[k], v) and np.array_equal(read[k], v)
    mapped["x"][:] = 0.0  # copy-on-write: the columns are writable, the file unchanged
    del mapped
    assert path.read_bytes() == before


def test_a_bad_text_row_is_named_by_its_line_in_the_file(tmp_path, cloud):
    """After a header line and 200 good rows, the bad value is on line 202 of the file."""
    xyz, _ = cloud
    rows = ["x y z"] + [" ".join(f"{v:.3f}" for v in r) for r in xyz[:200]] + ["1.0 2.0 abc"]
    p = tmp_path / "s.xyz"
    p.write_text("\n".join(rows) + "\n")
    with pytest.raises(InputError, match=r"'abc'.* at line 202, column 3") as e:
        read_points(p)
    assert str(p) in str(e.value)


def test_atomic_writes_get_the_permissions_of_a_plain_write(tmp_path):
    """mkstemp makes owner-only files; results other tools (a web server, a colleague's
    account) read must get what ``open(path, "w")`` would give, and a replaced file keeps
    its own permissions."""
    import os
    import stat

    from compute.atomic import atomic_write_text, new_file_mode

    old = os.umask(0o027)
    try:
        assert new_file_mode() == 0o640
        atomic_write_text(tmp_path / "new.json", "{}")
        plain = tmp_path / "plain.json"
        plain.write_text("{}")
        assert stat.S_IMODE((tmp_path / "new.json").stat().st_mode) == stat.S_IMODE(plain.stat().st_mode) == 0o640
        os.chmod(plain, 0o604)
        atomic_write_text(plain, "[]")
        assert plain.read_text() == "[]" and stat.S_IMODE(plain.stat().st_mode) == 0o604
    finally:
        os.umask(old)
