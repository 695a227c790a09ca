"""``rocksupport bench [SCAN]`` (``make bench``): stage timings next to plain library calls.

Not a test: it prints numbers for this machine. On one scan (default: the paper-sized
simulated drive ``data/sim_paper_s201/scan.ply``) it runs

1. **structure**: the pipeline from read to joint_planes, per stage wall and CPU seconds,
   total and peak resident memory (taken before anything else runs, so it is the
   pipeline's own peak); then the same operations done with plain open3d / scipy /
   hdbscan / CSF calls on the same data in the same process, each as a ratio
   plain / ours (> 1: ours is faster). The point-spacing row also compares the kNN
   estimate with the paper's 3-D Delaunay one on a slab of the processed cloud. Then
   (**warm**) the structure path once more in the same process, whose numba kernels,
   imports and thread pools are loaded by then, as in a service worker that has warmed
   itself (``compute.warmup``) or run a job: a fresh process spends ~5 s more on them.
2. **bolts**: the bolt stage with the DGCNN and with the geometric baseline on the same
   prepared cloud (``compute.bolts.bench.bench_prepared``), when the module is there.
3. **assessment** and **usd** rows from their own bench modules, when present.

The machine may be shared: CPU seconds (this process plus its finished children, i.e.
the joint-plane worker processes) are printed beside wall seconds; run it under ``nice``
and read both.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path

DEFAULT_SCAN = Path("data/sim_paper_s201/scan.ply")


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("scan", nargs="?", default=str(DEFAULT_SCAN),
                   help=f"scan to time (default {DEFAULT_SCAN}, simulated there first if missing: "
                        "`rocksupport simulate data/sim_paper_s201 --preset paper --seed 201`)")
    p.add_argument("--sections", default="structure,plain,warm,bolts,assessment,usd",
                   help="comma list of structure, plain, warm (the structure path again in this "
                        "process: kernels and imports loaded, as in a warmed service worker), bolts, "
                        "assessment, usd")
    p.add_argument("--slab-m", type=float, default=4.0,
                   help="length (m) of the slab of the processed cloud for the Delaunay spacing")
    p.add_argument("--json", help="also write the figures to this JSON file")


def _peak_mib(who=resource.RUSAGE_SELF) -> float:
    """Peak resident memory (MiB) of this process, or of its largest finished child.

    For this process it is Linux's VmHWM (the high-water mark of this program image, reset
    by exec), since ``ru_maxrss`` outlives an exec; elsewhere ``ru_maxrss``.
    """
    if who == resource.RUSAGE_SELF:
        try:
            with open("/proc/self/status") as f:
                for line in f:
                    if line.startswith("VmHWM:"):
                        return int(line.split()[1]) / 1024.0
        except OSError:
            pass
    return resource.getrusage(who).ru_maxrss / 1024.0


def _cpu() -> float:
    """CPU seconds of this process plus its finished children (the joint-plane workers)."""
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + c.ru_utime + c.ru_stime


class _Clock:
    """Progress hook recording wall and CPU seconds per pipeline stage."""

    def __init__(self):
        self.t0, self.wall, self.cpu = {}, {}, {}

    def __call__(self, stage: str, fraction: float, msg: str) -> None:
        if msg == "start":
            self.t0[stage] = (time.perf_counter(), _cpu())
        elif msg == "done" and stage in self.t0:
            w, c = self.t0.pop(stage)
            self.wall[stage] = time.perf_counter() - w
            self.cpu[stage] = _cpu() - c


def _timed(fn):
    w, c = time.perf_counter(), _cpu()
    out = fn()
    return out, time.perf_counter() - w, _cpu() - c


def bench_structure(scan: str | Path):
    """Pipeline read -> joint_planes on ``scan``; -> (figures dict, ctx)."""
    from compute.pipeline import default_config, run_pipeline

    cfg = default_config()
    for name in ("bolts", "assessment", "write", "reports", "usd"):
        getattr(cfg, name).enabled = False
    clock = _Clock()
    (result, ctx), wall, cpu = _timed(lambda: run_pipeline(scan, None, cfg, progress=clock,
                                                           stop_after="joint_planes"))
    stages = [{"stage": s, "wall_s": round(clock.wall[s], 3), "cpu_s": round(clock.cpu[s], 3)}
              for s in clock.wall]
    return {"scan": str(scan), "points_raw": result.input.points_raw,
            "points_processed": result.input.points_processed,
            "point_spacing_m": result.input.point_spacing_m, "support_radius_m": result.input.support_radius_m,
            "sets": len(result.sets or []), "planes": len(result.planes or []),
            "stages": stages, "total_wall_s": round(wall, 3), "total_cpu_s": round(cpu, 3),
            "peak_rss_mib": round(_peak_mib(), 1),
            "peak_child_rss_mib": round(_peak_mib(resource.RUSAGE_CHILDREN), 1), "messages": list(result.messages)}, ctx


def bench_plain(scan: str | Path, ctx, cfg=None, slab_m: float = 4.0) -> list[dict]:
    """The structure stages done with plain library calls on the same data.

    Rows: {"stage", "plain", "wall_s", "cpu_s", "note"}. ``ctx`` is the pipeline context of
    ``bench_structure`` (its processed cloud, features and sets feed the later rows).
    """
    import numpy as np
    import open3d as o3d
    from scipy.spatial import Delaunay, cKDTree

    from compute import joints as J
    from compute.config import PipelineConfig
    from compute.preprocess import cloth_floor, point_spacing

    cfg = cfg or PipelineConfig()
    rows = []

    def row(stage, plain, fn, note=""):
        out, w, c = _timed(fn)
        rows.append({"stage": stage, "plain": plain, "wall_s": round(w, 3), "cpu_s": round(c, 3), "note": note})
        return out

    pcd = row("read", "open3d.io.read_point_cloud", lambda: o3d.io.read_point_cloud(str(scan)))
    down = row("voxel", f"open3d voxel_down_sample({cfg.voxel.size_m})",
               lambda: pcd.voxel_down_sample(cfg.voxel.size_m))
    del pcd
    row("outliers", f"open3d remove_statistical_outlier({cfg.outliers.k}, {cfg.outliers.std_ratio}) on voxels",
        lambda: down.remove_statistical_outlier(cfg.outliers.k, cfg.outliers.std_ratio))
    del down
    xyz = ctx.xyz
    both = np.concatenate([xyz, ctx.floor_xyz]) if ctx.floor_xyz is not None else xyz
    row("floor", "CSF.do_filtering (same parameters)",
        lambda: cloth_floor(both, cfg.floor.cloth_resolution_factor * ctx.spacing, cfg.floor.iterations,
                            cfg.floor.threshold_m, cfg.floor.rigidness))
    parts = ctx.extra.get("floor_parts_s") or {}
    if parts:  # the stage does more than the cloth: say what its seconds were spent on
        rows[-1]["note"] = "ours: " + ", ".join(f"{k.replace('_', ' ')} {v:.2f} s" for k, v in parts.items()) + \
            (" (that spacing's KD-tree serves the spacing stage too)" if "spacing" in parts else "")
    # spacing: the paper's 3-D Delaunay vs our kNN estimate, on the same slab of the cloud
    ax = np.argmax(np.ptp(xyz, axis=0))
    lo = float(np.median(xyz[:, ax])) - slab_m / 2
    slab = xyz[(xyz[:, ax] >= lo) & (xyz[:, ax] < lo + slab_m)]
    dl = row("spacing", f"scipy Delaunay on a {slab_m:g} m slab ({len(slab):,} pts)",
             lambda: point_spacing(slab, method="delaunay"))
    knn = point_spacing(slab, cfg.spacing.sample, "knn")
    rows[-1]["note"] = f"slab: Delaunay PS {dl:.5f} m, kNN PS {knn:.5f} m, differ {100 * (knn - dl) / dl:+.2f} %"
    rows[-1]["delaunay_ps_m"], rows[-1]["knn_ps_m"] = dl, knn
    row("spacing", "scipy cKDTree k=2 on all points",
        lambda: cKDTree(xyz).query(xyz, k=2, workers=-1))
    r = float(ctx.radius)

    def o3d_features():
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
        pc.estimate_covariances(o3d.geometry.KDTreeSearchParamRadius(r))
        w, _ = np.linalg.eigh(np.asarray(pc.covariances))
        return w

    row("features", f"open3d estimate_covariances(radius {r:.3f}) + numpy eigh", o3d_features)
    planar = np.flatnonzero(ctx.planarity > cfg.joint_sets.planarity_min)
    mcs, ms = J.scaled_cluster_params(len(planar), cfg.joint_sets)

    def plain_hdbscan():
        import hdbscan

        from compute import orientation as ori
        n = ori.upward(ctx.normals[planar])
        # the paper's way: all planar poles, polar equal-angle projection
        dip = np.arccos(np.clip(n[:, 2], -1, 1))
        rr = np.tan(dip / 2)
        az = np.arctan2(n[:, 0], n[:, 1])
        return hdbscan.HDBSCAN(min_cluster_size=mcs, min_samples=ms).fit_predict(
            np.c_[rr * np.sin(az), rr * np.cos(az)])

    row("joint_sets", f"hdbscan.HDBSCAN({mcs}, {ms}) on all {len(planar):,} poles", plain_hdbscan)

    def plain_components():
        out = 0
        link = cfg.joint_planes.link_radius_m or r
        for k in range(int(ctx.set_id.max()) + 1 if len(ctx.set_id) else 0):
            p = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz[ctx.set_id == k]))
            out += int(np.asarray(p.cluster_dbscan(eps=link, min_points=1)).max() + 1)
        return out

    row("joint_planes", "open3d cluster_dbscan per set (components only)", plain_components)
    return rows


def bench_bolt_rows(ctx) -> list[dict]:
    try:
        from compute.bolts.bench import bench_prepared
    except ImportError as e:
        return [{"name": "bolts", "note": f"not available ({e})"}]
    out = []
    for methods in (("dgcnn",), ("geometric",)):
        try:
            import torch

            torch.set_num_threads(2)
            full = ctx.clean_xyz if ctx.clean_xyz is not None else ctx.xyz
            d = bench_prepared(ctx.xyz, ctx.curvature, full, methods, linearity=ctx.linearity,
                               removed_xyz=ctx.outlier_xyz)
            m = d[methods[0]]
            out.append({"name": f"bolts ({methods[0]})", "seconds": m["seconds"], "cpu_seconds": m["cpu_seconds"],
                        "steps_s": m["timings"], "rois": m["rois"], "bolts": m["bolts"],
                        "model_load_s": d.get("model_load_s")})
        except Exception as e:  # weights not trained yet, etc.: say so, keep benchmarking
            out.append({"name": f"bolts ({methods[0]})", "note": f"not available: {type(e).__name__}: {e}"})
    return out


def bench_assessment_rows() -> list[dict]:
    try:
        from compute.assessment.bench import bench_section
    except ImportError as e:
        return [{"name": "assessment", "note": f"not available ({e})"}]
    return bench_section()


def bench_usd_rows(ctx) -> list[dict]:
    import tempfile

    try:
        from usd_export.bench import run as usd_run
    except ImportError as e:
        return [{"name": "usd", "note": f"not available ({e})"}]
    from compute.model import Result
    from compute.outputs import write_stage

    with tempfile.TemporaryDirectory() as tmp:
        ctx.out_dir = Path(tmp)
        write_stage(ctx, None)
        res = Result.load(Path(tmp), with_points=True)
        rows = usd_run(res, Path(tmp))
    return [{"name": f"usd {n}", "seconds": round(s, 3), "bytes": b} for n, s, b in rows]


def format_structure(s: dict, plain: list[dict]) -> str:
    by = {}
    for p in plain:
        by.setdefault(p["stage"], []).append(p)
    lines = [f"structure path on {s['scan']}: {s['points_raw']:,} raw -> {s['points_processed']:,} processed "
             f"points, PS {s['point_spacing_m']} m, r {s['support_radius_m']} m, {s['sets']} sets, {s['planes']} planes",
             f"{'stage':<13}{'wall s':>9}{'cpu s':>9}   {'plain call':<58}{'wall s':>9}{'cpu s':>9}{'ratio':>8}"]
    for st in s["stages"]:
        ps = by.get(st["stage"], [])
        if not ps:
            lines.append(f"{st['stage']:<13}{st['wall_s']:>9.2f}{st['cpu_s']:>9.2f}")
        for i, p in enumerate(ps):
            ratio = f"{p['cpu_s'] / st['cpu_s']:>7.1f}x" if st["cpu_s"] >= 0.005 else "      -"
            head = f"{st['stage']:<13}{st['wall_s']:>9.2f}{st['cpu_s']:>9.2f}" if i == 0 else " " * 31
            lines.append(f"{head}   {p['plain'][:58]:<58}{p['wall_s']:>9.2f}{p['cpu_s']:>9.2f}{ratio}")
            if p.get("note"):
                lines.append(" " * 34 + p["note"])
    lines.append(f"{'total':<13}{s['total_wall_s']:>9.2f}{s['total_cpu_s']:>9.2f}   "
                 f"(target <= 30 s on 2 cores); peak RSS {s['peak_rss_mib'] / 1024:.2f} GiB (target <= 4 GiB), "
                 f"largest plane worker {s['peak_child_rss_mib'] / 1024:.2f} GiB (forked: shares the parent's pages)")
    lines.append("ratio = plain CPU s / ours CPU s (> 1: ours does it with less work; '-': ours reuses an "
                 "earlier result, e.g. the voxel grid of the outlier stage)")
    return "\n".join(lines)


def format_warm(warm: dict, cold: dict) -> str:
    """One line per run: the structure path in a fresh process and again in the same one."""
    def line(s):
        stages = ", ".join(f"{st['stage']} {st['wall_s']:.2f}" for st in s["stages"])
        return f"{stages}; total {s['total_wall_s']:.2f} s"

    return ("structure path, wall s per stage (target total <= 30 s):\n"
            f"  fresh process (CLI, a cold service worker): {line(cold)}\n"
            f"  warm process (a service worker after its warm-up or first job): {line(warm)}")


def main(args) -> int:
    from compute.errors import InputError

    scan = Path(args.scan)
    if not scan.exists() and scan == DEFAULT_SCAN:
        # a fresh checkout: make the paper-sized drive once (about a minute of CPU, 5.3 GiB peak)
        from compute.synthetic.config import SimConfig
        from compute.synthetic.simulate import simulate, write_sim

        print(f"bench: simulating the paper-sized drive into {scan.parent} (seed 201) ...", flush=True)
        write_sim(scan.parent, simulate(SimConfig.paper(seed=201)))
        # start again in a new program image, so the peak memory printed is the pipeline's
        # (VmHWM), not the simulator's (5.3 GiB when it ran in this process)
        if scan.exists():  # (else the error below, not a second simulation)
            print("bench: restarting to time the pipeline on it", flush=True)
            again = ["bench", str(scan), "--sections", args.sections, "--slab-m", str(args.slab_m)]
            os.execv(sys.executable, [sys.executable, "-m", "compute.cli", *again,
                                      *(["--json", args.json] if args.json else [])])
    if not scan.exists():
        raise InputError(f"bench scan {scan} does not exist; make it with `rocksupport simulate "
                         f"{scan.parent} --preset paper --seed 201` or name another scan")
    want = {s.strip() for s in args.sections.split(",") if s.strip()}
    unknown = want - {"structure", "plain", "warm", "bolts", "assessment", "usd"}
    if unknown:
        raise InputError(f"--sections: unknown section(s) {', '.join(sorted(unknown))}")
    out: dict = {}
    s, ctx = bench_structure(scan)
    out["structure"] = s
    if "warm" in want:  # right after the first run, before the plain calls load the machine
        del ctx  # one context at a time (peak memory); the second one serves the rows below
        out["structure_warm"], ctx = bench_structure(scan)
    plain = []
    if "plain" in want:
        plain = bench_plain(scan, ctx, slab_m=args.slab_m)
        out["plain"] = plain
    print(format_structure(s, plain))
    if "warm" in want:
        print(format_warm(out["structure_warm"], s))
    sys.stdout.flush()
    if "bolts" in want:
        out["bolts"] = bench_bolt_rows(ctx)
        for r in out["bolts"]:
            print(json.dumps(r))
    if "assessment" in want:
        out["assessment"] = bench_assessment_rows()
        for r in out["assessment"]:
            print(json.dumps(r))
    if "usd" in want:
        out["usd"] = bench_usd_rows(ctx)
        for r in out["usd"]:
            print(json.dumps(r))
    if args.json:
        from compute.atomic import atomic_write_text

        atomic_write_text(Path(args.json), json.dumps(out, indent=1, default=float))
    return 0
