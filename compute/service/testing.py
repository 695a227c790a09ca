"""Run ``rocksupport serve`` in a subprocess (tests, the demo, the benchmark).

``ServerProcess(data_dir, ...)`` starts the server on port 0, waits until its port file
appears and health says SERVING, and stops it with SIGTERM (SIGKILL on request or when it
does not exit in time). Children of the server (its workers) are listed for checks.
"""
from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path


class ServerProcess:
    def __init__(self, data_dir: str | Path, *args: str, host: str = "127.0.0.1", jobs: int = 1,
                 env: dict | None = None, log: str | Path | None = None, start_timeout_s: float = 180.0,
                 new_session: bool = False):
        self.data_dir = Path(data_dir)
        self.host, self.jobs, self.args = host, jobs, list(args)
        self.env = {**os.environ, **(env or {})}
        self.log_path = Path(log) if log else self.data_dir.parent / f"{self.data_dir.name}.server.log"
        self.start_timeout_s = start_timeout_s
        self.new_session = new_session  # own process group: a terminal's Ctrl-C reaches only the caller
        self.proc: subprocess.Popen | None = None
        self.port: int | None = None

    @property
    def target(self) -> str:
        return f"127.0.0.1:{self.port}"

    def start(self) -> "ServerProcess":
        self.data_dir.mkdir(parents=True, exist_ok=True)
        port_file = self.data_dir.parent / f".{self.data_dir.name}.port"
        port_file.unlink(missing_ok=True)
        cmd = [sys.executable, "-m", "compute.cli", "serve", "--host", self.host, "--port", "0",
               "--data-dir", str(self.data_dir), "--jobs", str(self.jobs), "--port-file", str(port_file),
               *self.args]
        self._log = open(self.log_path, "ab")
        self.proc = subprocess.Popen(cmd, stdout=self._log, stderr=subprocess.STDOUT, env=self.env,
                                     stdin=subprocess.DEVNULL, start_new_session=self.new_session)
        deadline = time.monotonic() + self.start_timeout_s
        while not port_file.exists():
            if self.proc.poll() is not None:
                raise RuntimeError(f"server exited with code {self.proc.returncode}:\n{self.log_tail()}")
            if time.monotonic() > deadline:
                self.kill()
                raise TimeoutError(f"server did not start in {self.start_timeout_s:.0f} s:\n{self.log_tail()}")
            time.sleep(0.1)
        self.port = int(port_file.read_text())
        return self

    def client(self, **kw):
        from compute.service.client import Client

        return Client(self.target, **kw)

    def children(self) -> list[int]:
        import psutil

        try:
            return [p.pid for p in psutil.Process(self.proc.pid).children(recursive=True)]
        except psutil.NoSuchProcess:
            return []

    def stop(self, timeout: float = 30.0) -> int:
        """SIGTERM and wait -> exit code (SIGKILL if it does not exit within ``timeout``)."""
        if self.proc is None or self.proc.poll() is not None:
            return self.proc.returncode if self.proc else 0
        self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise
        finally:
            self._log.close()

    def kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)

    def log_tail(self, n: int = 4000) -> str:
        try:
            return self.log_path.read_text(errors="replace")[-n:]
        except OSError:
            return ""

    def wait_warm(self, workers: int, timeout: float = 240.0) -> bool:
        """Wait until workers 0..workers-1 have each logged the end of their warm-up
        (``jobs._handle``: warmed up, or dropped it) -> whether they all did in time. A job
        submitted before then may wait for a warm-up's next cancellation check."""
        import re

        deadline = time.monotonic() + timeout
        while True:
            done = set(re.findall(r"worker (\d+) (?:warmed up in|dropped its warm-up)", self.log_tail(200_000)))
            if all(str(i) in done for i in range(workers)):
                return True
            if time.monotonic() > deadline:
                return False
            time.sleep(0.25)

    def __enter__(self):
        return self.start()

    def __exit__(self, *exc):
        try:
            self.stop()
        finally:
            self.kill()


# stages that compute (not read or write): a test that must act part-way through a job waits
# for the first progress event inside one of these (which one depends on the machine's speed:
# progress events are throttled, so a quick stage may send none mid-way)
COMPUTE_STAGES = ("outliers", "voxel", "floor", "spacing", "features", "joint_sets", "joint_planes")


@contextlib.contextmanager
def serving(srv: ServerProcess):
    """Start ``srv``, yield ``(srv, client)`` once health says SERVING; close and stop after."""
    srv.start()
    client = srv.client()
    try:
        client.wait_ready()
        yield srv, client
    finally:
        client.close()
        srv.stop()


def sim_scan(out_dir: str | Path, seed: int = 3, **overrides) -> Path:
    """A small simulated drive (~100 k raw points, a few bolts) for service tests -> scan.ply."""
    from compute.synthetic.config import SimConfig
    from compute.synthetic.simulate import simulate, write_sim

    base = dict(length_m=6.0, angular_step_deg=0.9, bolted_from_m=1.5, bolted_to_m=5.0)
    base.update(overrides)
    return write_sim(out_dir, simulate(SimConfig.small(seed=seed, **base)))["scan"]


def comparable(result) -> dict:
    """A result's dict without what legitimately differs between runs (paths, timings)."""
    d = result.to_dict()
    d.pop("timings_s", None)
    d["input"].pop("path", None)
    return d
