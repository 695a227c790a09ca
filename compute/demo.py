"""``make demo``: the whole product once, through the gRPC service.

1. the built-in sample scan (simulated 10 m drive: paper Scan-1 fabric, small preset at a
   0.17 deg step so that its bolts carry enough points to be found, seed 101) is generated
   unless it already exists;
2. ``rocksupport serve`` starts in a subprocess (127.0.0.1, a free port);
3. the scan is uploaded and run through the service with a progress bar from WatchJob;
4. every artefact is fetched into the output folder (sha256 checked);
5. ``rocksupport view --server ... --job ...`` opens the viewer on that job (what-if edits
   go to the service's EvaluateLayout) and prints its URLs;
6. the viewer and the server stop cleanly (SIGINT / SIGTERM), and the demo prints where
   the outputs went and how long each step took.

From a terminal the viewer runs until Ctrl-C. Where nobody can press it (stdin not a
terminal, or ``CI`` set) the viewer is checked to answer HTTP and is closed after
``DEMO_VIEW_SECONDS`` seconds (default 5); ``--no-view`` skips it, ``--view-seconds N``
overrides both.
"""
from __future__ import annotations

import argparse
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

SAMPLE_SEED = 101
SAMPLE_STEP_DEG = 0.17  # the small preset's 0.34 deg leaves a median of 8 points on a bolt bar
SAMPLE_DIR = Path("data") / f"sample_s{SAMPLE_SEED}"
VIEW_ENV = "DEMO_VIEW_SECONDS"
DEFAULT_CI_VIEW_S = 5.0


def say(msg: str = "") -> None:
    print(msg, flush=True)


def interactive() -> bool:
    return sys.stdin.isatty() and not os.environ.get("CI")


def view_seconds(args) -> float | None:
    """Seconds to keep the viewer open; None: until Ctrl-C; 0: no viewer."""
    if args.no_view:
        return 0.0
    if args.view_seconds is not None:
        return max(args.view_seconds, 0.0) or None
    env = os.environ.get(VIEW_ENV)
    if env:
        try:
            return max(float(env), 0.0)
        except ValueError:
            from compute.errors import InputError

            raise InputError(f"{VIEW_ENV}={env!r} is not a number of seconds") from None
    return None if interactive() else DEFAULT_CI_VIEW_S


def sample_scan(folder: Path, times: dict) -> Path:
    """The sample scan, simulated into ``folder`` unless it is already there."""
    scan = folder / "scan.ply"
    if scan.is_file() and (folder / "gt.json").is_file():
        say(f"sample scan: {scan} (already there)")
        return scan
    from compute.synthetic.config import PAPER_FABRIC, SimConfig
    from compute.synthetic.simulate import simulate, write_sim

    say(f"sample scan: simulating {folder} (paper Scan-1 fabric, small preset at a {SAMPLE_STEP_DEG} deg "
        f"step, seed {SAMPLE_SEED}) ...")
    t0 = time.perf_counter()
    sim = simulate(SimConfig.small(seed=SAMPLE_SEED, fabric=PAPER_FABRIC, angular_step_deg=SAMPLE_STEP_DEG))
    write_sim(folder, sim)
    times["simulate"] = time.perf_counter() - t0
    st = sim.gt.stats
    say(f"  {st['points']:,} points, {st['bolts']} bolts, {len(sim.gt.sets)} joint sets "
        f"in {times['simulate']:.1f} s")
    return scan


def pipeline_options() -> tuple[dict, str]:
    """The demo runs the defaults; the geometric bolt baseline only while the trained
    segmenter's weights are not in the tree."""
    from compute.bolts.infer import DEFAULT_WEIGHTS

    if DEFAULT_WEIGHTS.is_file():
        return {}, "default pipeline (DGCNN bolt segmenter)"
    return {"bolts": {"method": "geometric"}}, (f"default pipeline, but bolts.method=geometric: no trained "
                                                f"weights at {DEFAULT_WEIGHTS} yet")


def _free_port(preferred: int) -> int:
    """``preferred`` (and the next one, for the XR page) if both are free, else 0 (any)."""
    for p in (preferred, preferred + 1):
        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", p))
            except OSError:
                return 0
    return preferred


def _sigint_default() -> None:
    """In the viewer child: SIGINT back to its default even if this process ignores it
    (a background job), so ``stop()`` takes the viewer's own Ctrl-C path."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def xr_available() -> bool:
    """The viewer's WebXR page needs three.js from npm (viewer/xr/node_modules)."""
    from viewer.xr.server import NODE

    return (NODE / "three" / "build" / "three.module.js").is_file()


class Viewer:
    """``rocksupport view`` in a subprocess (own process group); its output is echoed."""

    def __init__(self, server: str, job_id: str, cache: Path, port: int, log: Path):
        cmd = [sys.executable, "-m", "compute.cli", "view", "--server", server, "--job", job_id,
               "--cache", str(cache), "--port", str(port)]
        if not xr_available():
            say("  (no XR page: three.js is not installed under viewer/xr/node_modules; `make setup` runs npm ci)")
            cmd += ["--xr-port", "-1"]
        self.urls: list[str] = []
        self.ready = threading.Event()
        self.log = open(log, "w")
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     stdin=subprocess.DEVNULL, start_new_session=True, bufsize=1,
                                     preexec_fn=_sigint_default)
        self._t = threading.Thread(target=self._pump, daemon=True)
        self._t.start()

    def _pump(self) -> None:
        for line in self.proc.stdout:
            self.log.write(line)
            self.log.flush()
            if line.startswith(("viewer:", "XR page:")):
                say("  " + line.rstrip())
                self.urls += re.findall(r"https?://\S+", line)
                if line.startswith("viewer:"):
                    self.ready.set()
        self.ready.set()

    def wait_ready(self, timeout: float) -> bool:
        self.ready.wait(timeout)
        return bool(self.urls) and self.proc.poll() is None

    def check_http(self) -> int:
        with urllib.request.urlopen(self.urls[0], timeout=10) as r:
            return r.status

    def stop(self, timeout: float = 15.0) -> int:
        """SIGINT (the viewer's own Ctrl-C path: it stops its servers), then SIGTERM, then SIGKILL."""
        for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            if self.proc.poll() is not None:
                break
            self.proc.send_signal(sig)
            try:
                self.proc.wait(wait)
            except subprocess.TimeoutExpired:
                continue
        self._t.join(5)
        self.log.close()
        return self.proc.returncode


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    p.add_argument("--sample", default=str(SAMPLE_DIR), help=f"sample scan folder (default {SAMPLE_DIR})")
    p.add_argument("--no-view", action="store_true", help="do not open the viewer")
    p.add_argument("--view-seconds", type=float, default=None,
                   help=f"close the viewer after N s (default: until Ctrl-C from a terminal, "
                        f"${VIEW_ENV} or {DEFAULT_CI_VIEW_S:.0f} s otherwise; 0 = until Ctrl-C)")
    p.add_argument("--view-port", type=int, default=8080, help="viewer port (default 8080, else any free)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    from compute.service.client import run_submit
    from compute.service.testing import ServerProcess
    from rocksupport.v1 import service_pb2 as spb

    t_all = time.perf_counter()
    times: dict[str, float] = {}
    out = Path(args.out)
    result_dir, data_dir = out / "result", out / "server"
    out.mkdir(parents=True, exist_ok=True)
    view_s = view_seconds(args)
    scan = sample_scan(Path(args.sample), times)
    options, what = pipeline_options()
    say(f"pipeline: {what}")

    say(f"server: starting rocksupport serve (data dir {data_dir}) ...")
    t0 = time.perf_counter()
    srv = ServerProcess(data_dir, log=out / "server.log", new_session=True)
    viewer = None
    stopped = False
    try:
        srv.start()
        c = srv.client()
        c.wait_ready()
        times["server start"] = time.perf_counter() - t0
        say(f"  listening on {srv.target} (health SERVING) in {times['server start']:.1f} s; log {out / 'server.log'}")

        t0 = time.perf_counter()
        up: dict = {}

        def note(msg: str) -> None:
            if msg.startswith("uploaded"):
                up["t"] = time.perf_counter() - t0
            elif msg.startswith("job") and "done" in msg:
                up["job_end"] = time.perf_counter()
            say("  " + msg)

        final, files = run_submit(c, str(scan), options, str(result_dir), show_progress=not args.no_progress,
                                  say=note)
        state = spb.JobState.Name(final.state)
        times["upload"] = up.get("t", 0.0)
        times["job"] = final.finished_unix - final.started_unix if final.finished_unix else 0.0
        if state != "DONE":
            say(f"demo: the job ended {state}: {final.error}")
            return 1
        times["fetch"] = time.perf_counter() - up.get("job_end", t0)
        from compute.pipeline import STAGES

        order = [name for name, _, _ in STAGES]
        stages = ", ".join(f"{k} {final.timings_s[k]:.1f}" for k in order if k in final.timings_s)
        say(f"  stages (s): {stages}")
        r = c.result(final.job_id)
        say(f"  result: {len(r.sets or [])} joint sets, {len(r.planes or [])} planes, {len(r.bolts or [])} bolts; "
            f"unsupported sets {list(r.assessment.unsupported_set_ids) if r.assessment else 'n/a'}")
        c.close()

        if view_s != 0.0:
            t0 = time.perf_counter()
            port = _free_port(args.view_port)
            say(f"viewer: rocksupport view --server {srv.target} --job {final.job_id} ...")
            viewer = Viewer(srv.target, final.job_id, result_dir, port, out / "viewer.log")
            if not viewer.wait_ready(300):
                say(f"demo: the viewer did not start (see {out / 'viewer.log'})")
                return 1
            times["viewer ready"] = time.perf_counter() - t0
            status = viewer.check_http()
            say(f"  viewer answers HTTP {status}; what-if edits are evaluated by the server (EvaluateLayout)")
            if view_s is None:
                signal.signal(signal.SIGINT, signal.default_int_handler)  # even if inherited as ignored
                say("  press Ctrl-C to close the viewer and stop the server")
                try:
                    while viewer.proc.poll() is None:
                        time.sleep(0.5)
                except KeyboardInterrupt:
                    say("")
            else:
                say(f"  non-interactive: closing the viewer after {view_s:.0f} s "
                    f"(--view-seconds / ${VIEW_ENV}; --no-view to skip)")
                time.sleep(view_s)
            rc = viewer.stop()
            say(f"viewer: stopped (exit {rc})")
            viewer = None

        t0 = time.perf_counter()
        rc = srv.stop()
        stopped = True
        times["server stop"] = time.perf_counter() - t0
        say(f"server: stopped cleanly on SIGTERM (exit {rc}) in {times['server stop']:.1f} s")
    except KeyboardInterrupt:
        say("demo: interrupted")
        return 130
    finally:
        if viewer is not None:
            viewer.stop()
        if not stopped:
            try:
                srv.stop()
            except Exception:  # noqa: BLE001 - already reporting another problem
                srv.kill()
    times["total"] = time.perf_counter() - t_all
    names = sorted(p.name for p in result_dir.iterdir())
    say("")
    say("demo outputs:")
    say(f"  sample scan    {scan}  (ground truth: {scan.parent / 'gt.json'})")
    say(f"  results        {result_dir}/  ({len(names)} files: {', '.join(names)})")
    for name in ("report.html", "scene.usdc", "stereonet.png"):
        if (result_dir / name).is_file():
            say(f"  {name:<14} {result_dir / name}")
    say(f"  server         data dir {data_dir}/ (SQLite job store, scans, jobs), log {out / 'server.log'}")
    say("wall times: " + ", ".join(f"{k} {v:.1f} s" for k, v in times.items()))
    return 0


def main(argv: list[str] | None = None) -> int:
    from compute.errors import InputError

    p = argparse.ArgumentParser(prog="python -m compute.demo", description=__doc__.splitlines()[0])
    configure(p)
    args = p.parse_args(argv)
    try:
        return run(args)
    except InputError as e:
        print(f"demo: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
