"""Sizes and write times of scene.usdc / georef.usda / scene.glb / scene.usdz, plus
read_stage time and UsdValidation error counts, for one result.

usage: python -m usd_export.bench [RESULT_DIR] [-o OUT]
RESULT_DIR holds results.json + points.ply from ``rocksupport run``; without it a
synthetic paper-sized result is used (~700 k points, 200 planes, 100 bolts).
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path


def run(result, out: Path, usdz_max_points: int = 200_000) -> list[tuple[str, float, int]]:
    """Write the four files of ``result`` into ``out``; rows (file, seconds, bytes)."""
    from usd_export.glb import write_glb
    from usd_export.stage import stage_offset, write_georef, write_stage
    from usd_export.usdz import write_usdz

    import trimesh  # noqa: F401  (import cost ~1-2 s, not part of the write time)

    jobs = [("scene.usdc", lambda p: write_stage(result, p)),
            ("georef.usda", lambda p: write_georef(out / "scene.usdc", p, stage_offset(result))),
            ("scene.glb", lambda p: write_glb(result, p)),
            ("scene.usdz", lambda p: write_usdz(result, p, usdz_max_points))]
    rows = []
    for name, write in jobs:
        t0 = time.perf_counter()
        write(out / name)
        rows.append((name, time.perf_counter() - t0, (out / name).stat().st_size))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m usd_export.bench")
    ap.add_argument("result_dir", nargs="?")
    ap.add_argument("-o", "--out", help="folder for the files (default: a temporary one)")
    args = ap.parse_args(argv)
    from compute.model import Result
    from usd_export.reader import read_stage
    from usd_export.validation import validation_errors

    t0 = time.perf_counter()
    if args.result_dir:
        result = Result.load(args.result_dir, with_points=True)
        source = f"pipeline result {args.result_dir}"
    else:
        from usd_export.sample import sample_result

        result = sample_result(n_points=700_000, n_planes=200, n_bolts=100, seed=0)
        source = "synthetic usd_export.sample"
    print(f"{source}: {len(result.points or [])} points, {len(result.planes or [])} planes, "
          f"{len(result.bolts or [])} bolts ({time.perf_counter() - t0:.1f} s to load)")
    with tempfile.TemporaryDirectory(prefix="rs-usd-bench-") as tmp:
        out = Path(args.out) if args.out else Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        rows = run(result, out)
        print(f"{'file':<12} {'write s':>8} {'MB':>8}")
        for name, s, size in rows:
            print(f"{name:<12} {s:8.2f} {size / 1e6:8.2f}")
        t0 = time.perf_counter()
        back = read_stage(out / "scene.usdc")
        print(f"read_stage(scene.usdc): {time.perf_counter() - t0:.2f} s, {len(back.points or [])} points")
        for name in ("scene.usdc", "georef.usda", "scene.usdz"):
            t0 = time.perf_counter()
            errs = validation_errors(out / name)
            print(f"UsdValidation {name}: {len(errs)} errors ({time.perf_counter() - t0:.2f} s) {errs[:3]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
