"""Viewer timings (not a test): start-up to the first complete scene, and the latency of
a what-if drag event.

    python -m viewer.bench RESULT [--drags 60] [--max-points 1000000] [--json OUT.json]

1. ``rocksupport view RESULT`` in a subprocess; headless Chromium opens the printed URL.
   Reports the seconds from the process start to the URL being printed (load + LOD +
   assessment + GUI) and to the first complete scene (panels shown and the cloud drawn:
   the scene part of a screenshot is not blank).
2. In process, with one browser connected: gizmo update events (the same callback a
   browser drag calls) move a bolt along the drive; per event, the assessment time and
   the time from the event to the scene, panels and minimap being queued for every client
   (wall clock, and the CPU time of that thread, which does not depend on the machine's load).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from .shots import ARGS, CHROMIUM, SCENE_CANVAS


def _pct(v, q):
    return float(np.percentile(np.asarray(v, float), q)) if len(v) else float("nan")


def startup(result: str, max_points: int, port: int = 8093) -> dict:
    from io import BytesIO

    from PIL import Image
    from playwright.sync_api import sync_playwright

    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "compute.cli", "view", result, "--port", str(port),
                             "--max-points", str(max_points)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, bufsize=1)
    out = {}
    try:
        lines = []
        url = None
        while url is None:
            line = proc.stdout.readline()
            if not line:
                raise RuntimeError("rocksupport view exited:\n" + "".join(lines))
            lines.append(line)
            if line.startswith("viewer:"):
                url = line.split()[1]
                lines.append(proc.stdout.readline())  # the XR page's line follows
        out["printed_s"] = time.perf_counter() - t0
        out["printed"] = [x.strip() for x in lines if x.startswith(("viewer:", "XR page:"))]
        with sync_playwright() as p:
            b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
            page = b.new_page(viewport={"width": 1200, "height": 800})
            page.set_default_timeout(300_000)
            page.goto(url)
            page.get_by_text("outside all cones").first.wait_for()
            out["panels_s"] = time.perf_counter() - t0
            while True:
                if page.evaluate(SCENE_CANVAS):
                    img = np.asarray(Image.open(BytesIO(page.screenshot())).convert("L"))[:, :750]
                    if img.std() > 10:
                        break
                if time.perf_counter() - t0 > 600:
                    raise TimeoutError("no scene after 600 s")
                time.sleep(0.2)
            out["first_scene_s"] = time.perf_counter() - t0
            b.close()
    finally:
        proc.terminate()
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
    return out


class _Target:
    def __init__(self, position, wxyz):
        self.position, self.wxyz = position, wxyz


class _Event:
    def __init__(self, target, phase):
        self.target, self.phase = target, phase


def drags(result: str, n: int, max_points: int) -> dict:
    from playwright.sync_api import sync_playwright

    from .app import ViewerApp
    from .design import DesignModel
    from .geometry import quat_from_z
    from .loader import load_result

    t = time.perf_counter()
    model = DesignModel(load_result(result))
    app = ViewerApp(model, port=0, max_points=max_points)
    out = {"points": len(model.result.points), "shown": len(app.view.cloud_xyz), "sets": len(model.sets),
           "planes": len(model.planes), "bolts": len(model.active()), "load_s": time.perf_counter() - t}
    try:
        with sync_playwright() as p:
            b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
            page = b.new_page(viewport={"width": 1000, "height": 700})
            page.set_default_timeout(300_000)
            page.goto(f"http://127.0.0.1:{app.port}/")
            page.get_by_text("outside all cones").first.wait_for()
            t1 = time.perf_counter()
            while app.stereo and app.stereo.renders < 1 and time.perf_counter() - t1 < 120:
                time.sleep(0.1)  # steady state: the first stereonet and the initial scene are out
            time.sleep(2.0)
            bolt = max(model.active(), key=lambda x: (x.head[2], -x.id))  # a back bolt
            app.select_bolt(bolt.id)
            d = model.surface.drive_dir
            c0 = model.to_scene(bolt.collar)
            q = quat_from_z(np.asarray(bolt.axis))[0]
            app.drag_ms.clear()
            evals, statuses, cpu = [], set(), []
            app._on_gizmo(_Event(_Target(c0, q), "start"))
            for k in range(1, n + 1):
                pos = c0 + d * (4.0 * k / n)  # 4 m along the drive, as a hand would drag
                c = time.thread_time()
                app._on_gizmo(_Event(_Target(pos, q), "end" if k == n else "update"))
                cpu.append((time.thread_time() - c) * 1e3)
                evals.append(model.eval_ms)
                bb = model.bolt(bolt.id)
                statuses.add((tuple(bb.inside_cone_set_ids), tuple(bb.crossed_plane_ids)))
                time.sleep(0.05)  # ~20 Hz, like a hand
            time.sleep(1.0)
            b.close()
        dm = list(app.drag_ms)
        out.update(drag_events=len(dm), drag_ms_median=_pct(dm, 50), drag_ms_p95=_pct(dm, 95),
                   drag_ms_max=max(dm), drag_cpu_ms_median=_pct(cpu, 50), drag_cpu_ms_p95=_pct(cpu, 95),
                   assess_ms_median=_pct(evals, 50), assess_ms_p95=_pct(evals, 95),
                   distinct_states=len(statuses), stereonet_renders=app.stereo.renders if app.stereo else 0)
    finally:
        app.stop()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="viewer start-up and drag latency")
    ap.add_argument("result")
    ap.add_argument("--drags", type=int, default=60)
    ap.add_argument("--max-points", type=int, default=1_000_000)
    ap.add_argument("--json")
    ap.add_argument("--skip-startup", action="store_true")
    a = ap.parse_args(argv)
    rep = {"result": a.result}
    if not a.skip_startup:
        rep["startup"] = startup(a.result, a.max_points)
        print(json.dumps(rep["startup"], indent=1), flush=True)
    rep["drag"] = drags(a.result, a.drags, a.max_points)
    print(json.dumps(rep["drag"], indent=1), flush=True)
    if a.json:
        Path(a.json).write_text(json.dumps(rep, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
