"""Worker processes that run pipeline jobs for the server (CPU bound, off the server's GIL).

Each worker is a ``spawn`` child started before the gRPC server. It takes one task at a
time from its own queue, runs ``compute.pipeline.run_pipeline`` into a temporary job folder
and renames that folder into place only on success, so a cancelled, failed or killed job
never leaves half-written artefacts. Progress goes back on a shared event queue; cancel is
a shared integer: the worker's ``cancel()`` is true while it holds the running job's key.
A worker dies with its server (PR_SET_PDEATHSIG, plus a watchdog on the parent pid).
Until its first task arrives a worker warms itself (``compute.warmup``: the pipeline once
on a small synthetic section, loading the kernels, imports and network a job needs); the
task drops that run at its next cancellation check.
"""
from __future__ import annotations

import ctypes
import gc
import hashlib
import importlib
import importlib.util
import os
import shutil
import signal
import threading
import time
import traceback
from pathlib import Path

PROGRESS_INTERVAL_S = 0.1  # at most ~10 progress events a second per job (plus stage edges)


def _die_with_parent(parent_pid: int) -> None:
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except OSError:
        pass

    def watch():
        while True:
            if os.getppid() != parent_pid:
                os._exit(1)
            time.sleep(0.5)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


def _preload() -> None:
    """Import the pipeline and the stage modules that exist, so a job starts warm."""
    from compute import pipeline

    for _, target, _ in pipeline.STAGES:
        mod = target.split(":")[0]
        try:
            if importlib.util.find_spec(mod) is not None:
                importlib.import_module(mod)
        except Exception:  # a stage being written may not import yet; the job will say so
            pass


def planned_stages(cfg, writes: bool = True) -> list[str]:
    """Names of the stages run_pipeline will run for ``cfg`` (same skip rules)."""
    from compute.pipeline import STAGES

    out = []
    for name, _, cfg_name in STAGES:
        sub = getattr(cfg, cfg_name, None)
        if sub is not None and getattr(sub, "enabled", True) is False:
            continue
        if not writes and name in ("write", "reports", "usd"):
            continue
        out.append(name)
    return out


def manifest(folder: Path) -> list[dict]:
    """Every file under ``folder`` (relative posix names) with size and sha256."""
    out = []
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            h = hashlib.sha256()
            with open(p, "rb") as f:
                while block := f.read(1 << 20):
                    h.update(block)
            out.append({"name": p.relative_to(folder).as_posix(), "size_bytes": p.stat().st_size,
                        "sha256": h.hexdigest()})
    return out


class _Progress:
    """The pipeline's progress callback: events with stage index and timings, throttled to
    one per PROGRESS_INTERVAL_S with a trailing flush, so the latest state of a stage
    (e.g. "PCA over ... points" right after its start edge) always goes out, at most one
    interval late. Stage edges (start, done) go out at once."""

    def __init__(self, key: int, events, stages: list[str]):
        self.key, self.events, self.stages = key, events, stages
        self.timings: dict[str, float] = {}
        self.stage, self.t_stage, self.last = None, 0.0, 0.0
        self.pending: dict | None = None
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, daemon=True, name="progress-flush")
        self._flusher.start()

    def __call__(self, stage: str, fraction: float, message: str = "") -> None:
        now = time.perf_counter()
        with self.lock:
            edge = stage != self.stage or fraction <= 0.0 or fraction >= 1.0
            if stage != self.stage:
                if self.stage is not None and self.stage not in self.timings:
                    self.timings[self.stage] = round(now - self.t_stage, 4)
                self.stage, self.t_stage = stage, now
            if fraction >= 1.0 and message == "done":
                self.timings[stage] = round(now - self.t_stage, 4)
            idx = self.stages.index(stage) if stage in self.stages else -1
            ev = {"stage": stage, "stage_index": idx, "stage_count": len(self.stages),
                  "fraction": float(min(max(fraction, 0.0), 1.0)), "message": str(message)[:500],
                  "timings": dict(self.timings)}
            if not edge and now - self.last < PROGRESS_INTERVAL_S:
                self.pending = ev  # sent by the flusher unless a newer event replaces it
                return
            self._send(ev, now)

    def _send(self, ev: dict, now: float) -> None:
        self.pending, self.last = None, now
        self.events.put(("progress", self.key, ev))

    def _flush_loop(self) -> None:
        while not self._stop.wait(PROGRESS_INTERVAL_S / 2):
            with self.lock:
                now = time.perf_counter()
                if self.pending is not None and now - self.last >= PROGRESS_INTERVAL_S:
                    self._send(self.pending, now)

    def close(self) -> None:
        """Stop the flusher; a pending event is dropped (the terminal event follows)."""
        self._stop.set()
        self._flusher.join(1.0)
        with self.lock:
            self.pending = None


def run_task(task: dict, events, cancel_value) -> None:
    """Run one job; always ends with exactly one terminal event on ``events``."""
    from compute.errors import Cancelled, InputError
    from compute.pipeline import config_from_dict, run_pipeline

    key = task["key"]
    work, final = Path(task["work_dir"]), Path(task["final_dir"])
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    prog = None

    def timings() -> dict:
        return dict(prog.timings) if prog else {}

    try:
        cfg = config_from_dict(task["options"])
        prog = _Progress(key, events, planned_stages(cfg))
        events.put(("started", key, {"pid": os.getpid(), "stage_count": len(prog.stages)}))
        result, _ = run_pipeline(task["scan_path"], work, cfg, prog, lambda: cancel_value.value == key)
        if cancel_value.value == key:
            raise Cancelled("job cancelled")
        files = manifest(work)
        if final.exists():
            shutil.rmtree(final)
        os.replace(work, final)
        terminal = ("done", key, {"timings": dict(result.timings_s), "artifacts": files})
    except Cancelled:
        terminal = ("cancelled", key, {"timings": timings()})
    except InputError as e:
        terminal = ("failed", key, {"error": str(e), "timings": timings()})
    except Exception as e:  # a bug or a missing stage: one clear line to the client, trace in the log
        stage = prog.stage if prog else "setup"
        traceback.print_exc()
        terminal = ("failed", key, {"error": f"stage {stage!r} failed: {type(e).__name__}: {e}",
                                    "timings": timings()})
    if prog is not None:
        prog.close()
    # the half-written folder is gone before anyone hears the job ended
    shutil.rmtree(work, ignore_errors=True)
    events.put(terminal)
    gc.collect()


def worker_main(slot: int, tasks, events, cancel_value, parent_pid: int, warm: bool = True) -> None:
    """Entry point of a worker process (multiprocessing spawn target); ``warm``: warm up
    while idle before the first task (``rocksupport serve --no-warm-up``: no)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the server decides when workers stop
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _die_with_parent(parent_pid)
    _preload()
    events.put(("ready", slot, {"pid": os.getpid()}))
    if warm:
        from compute.warmup import warm_up

        seconds = warm_up(cancel=lambda: not tasks.empty())  # while idle; the first task drops it
        events.put(("warm", slot, {"seconds": seconds}))
    while True:
        task = tasks.get()
        if task is None:
            return
        run_task(task, events, cancel_value)
        events.put(("idle", slot, {}))
