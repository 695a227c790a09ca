"""The stereonet panel image: compute.stereonet rendered for the current layout, in a
background thread so that a drag never waits for matplotlib."""
from __future__ import annotations

import copy
import dataclasses
import io
import threading
import time

import numpy as np

from .design import DesignModel


def snapshot(model: DesignModel):
    """A Result holding the model's current layout (copied under its lock)."""
    with model.lock:
        return dataclasses.replace(model.result, bolts=copy.deepcopy(model.active()),
                                   assessment=model.assessment, points=None)


def stereonet_png(model: DesignModel, dpi: int = 60, result=None) -> bytes:
    """PNG bytes of the stereonet of the model's current (proposed) layout."""
    from compute.stereonet import render_stereonet, stereonet_png_bytes

    r = result if result is not None else snapshot(model)
    fig = render_stereonet(r, half_angle=model.config.cone_half_angle_deg)
    return stereonet_png_bytes(fig, dpi=dpi)


def png_to_array(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


class StereonetWorker:
    """Renders after each change (latest state wins) and hands the image to ``show``.

    Requests are debounced by ``quiet_s``: during a drag (events at ~20 Hz) the net waits
    until the hand pauses or lets go, so that matplotlib never holds the GIL while the
    drag's own updates should go out (each render costs 0.2-0.5 s of CPU)."""

    def __init__(self, model: DesignModel, show, dpi: int = 60, quiet_s: float = 0.25):
        self.model, self.show, self.dpi, self.quiet_s = model, show, dpi, quiet_s
        self._last = 0.0
        self._want = threading.Event()
        self._stop = False
        self.renders = 0
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, name="stereonet", daemon=True)
        self._thread.start()

    def request(self) -> None:
        self._last = time.monotonic()
        self._want.set()

    def _run(self) -> None:
        while not self._stop:
            self._want.wait()
            if self._stop:
                return
            while not self._stop and time.monotonic() - self._last < self.quiet_s:
                time.sleep(self.quiet_s / 5)
            self._want.clear()
            try:
                png = stereonet_png(self.model, self.dpi, snapshot(self.model))
                self.show(png_to_array(png))
                self.renders += 1
            except Exception as e:  # a broken plot must not take the viewer down
                self.error = f"{type(e).__name__}: {e}"

    def stop(self, timeout_s: float = 5.0) -> None:
        """Stop and wait for a render in progress (a daemon thread still inside matplotlib
        when the interpreter exits aborts the process)."""
        self._stop = True
        self._want.set()
        if self._thread is not threading.current_thread():
            self._thread.join(timeout_s)
