"""``rocksupport view``: the web viewer (viser) and its WebXR page over a result.

configure() imports nothing heavy; main() loads the result, builds the what-if model,
starts the viser server and the XR page, prints both URLs and serves until Ctrl-C.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from compute.errors import InputError


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("path", nargs="?", help="a result folder or a scene.usdc stage")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8080, help="viser port (default 8080; 0 = any free)")
    p.add_argument("--xr-port", type=int, default=None,
                   help="port of the WebXR page (default: the viser port + 1; -1 = no XR page)")
    p.add_argument("--proposal", metavar="LAYER", help="load a saved proposal (.usda layer or proposal.csv)")
    p.add_argument("--export-html", metavar="OUT.html", help="write a self-contained read-only page and exit")
    p.add_argument("--max-points", type=int, default=1_000_000,
                   help="point budget sent to the browser (voxel LOD; default 1e6)")
    p.add_argument("--voxel", type=float, default=0.0, help="minimum LOD voxel in metres (default 0: none)")
    p.add_argument("--cone-half-angle", type=float, default=None, help="assessment cone half-angle (deg)")
    p.add_argument("--bolt-length", type=float, default=None, help="default bolt length (m)")
    p.add_argument("--server", metavar="HOST:PORT", help="view a job of a rocksupport gRPC server")
    p.add_argument("--job", metavar="ID", help="job id on --server")
    p.add_argument("--cache", default=None, help="folder for a server job's artefacts (default: a temp dir)")


def _config(args):
    from compute.config import AssessmentConfig

    cfg = AssessmentConfig()
    if args.cone_half_angle is not None:
        cfg.cone_half_angle_deg = args.cone_half_angle
    if args.bolt_length is not None:
        cfg.bolt_length_m = args.bolt_length
    cfg.validate()
    return cfg


def _check(args) -> None:
    if (args.server is None) != (args.job is None):
        raise InputError("--server and --job go together")
    if args.server is None and not args.path:
        raise InputError("give a result folder / scene.usdc, or --server HOST:PORT --job ID")
    if args.max_points <= 0:
        raise InputError(f"option --max-points={args.max_points} must be > 0")
    if args.voxel < 0:
        raise InputError(f"option --voxel={args.voxel} must be >= 0")
    if not (0 <= args.port <= 65535):
        raise InputError(f"option --port={args.port} out of range")


def build(args):
    """(model, app-kwargs) for the parsed args; shared by main() and the tests."""
    from .design import DesignModel
    from .loader import fetch_job, load_result, stage_in

    _check(args)
    cfg = _config(args)
    evaluator = None
    if args.server:
        import tempfile

        dest = Path(args.cache or tempfile.mkdtemp(prefix=f"rocksupport-view-{args.job}-"))
        path = fetch_job(args.server, args.job, dest)
        from .remote import remote_evaluator

        evaluator = remote_evaluator(args.server, args.job)
    else:
        path = Path(args.path)
    result = load_result(path)
    base_stage = path if path.is_file() else stage_in(path)
    model = DesignModel(result, cfg, evaluator=evaluator)
    return model, dict(base_stage=base_stage, folder=path if path.is_dir() else path.parent)


def main(args) -> int:
    t0 = time.perf_counter()
    from .app import ViewerApp, wait_forever
    from .export import export_html

    model, info = build(args)
    if args.export_html:
        n = export_html(model, args.export_html, max_points=args.max_points, voxel_m=args.voxel,
                        proposal=args.proposal)
        print(f"wrote {args.export_html} ({n / 1e6:.1f} MB): open it in a browser, no server needed")
        return 0
    app = ViewerApp(model, host=args.host, port=args.port, max_points=args.max_points, voxel_m=args.voxel,
                    base_stage=info["base_stage"],
                    proposal_path=Path(args.proposal) if args.proposal else info["folder"] / "proposal.usda")
    if args.proposal:
        app.load_proposal(args.proposal)
    xr = None
    if args.xr_port != -1:
        from .xr.server import XRServer

        xr_port = args.xr_port if args.xr_port is not None else (app.port + 1)
        xr = XRServer(model, app, host=args.host, port=xr_port, folder=info["folder"])
    host = "localhost" if args.host in ("127.0.0.1", "0.0.0.0") else args.host
    print(f"viewer:   http://{host}:{app.port}  ({len(app.view.cloud_xyz):,} points shown, "
          f"{len(model.active())} bolts, {len(model.planes)} planes; ready in {time.perf_counter() - t0:.1f} s)")
    if xr:
        print(f"XR page:  http://{host}:{xr.port}/  (Enter VR where the browser supports immersive-vr)")
    sys.stdout.flush()
    try:
        wait_forever()
    finally:
        if xr:
            xr.stop()
        app.stop()
    return 0
