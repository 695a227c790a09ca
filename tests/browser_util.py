"""Helpers shared by the headless-Chromium tests (viewer pages, XR page)."""
from __future__ import annotations

import time

from viewer.shots import ARGS, CHROMIUM, SCENE_CANVAS  # noqa: F401  (one launch recipe)

T, T_MS = 30, 30_000  # upper bounds of waits (a loaded 2-core machine), not thresholds
W, H = 960, 640  # software WebGL: fewer pixels, faster frames


def wait_until(cond, timeout=15.0, what="condition"):
    t = time.time()
    while time.time() - t < timeout:
        v = cond()
        if v:
            return v
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")

def open_tab(page, name: str) -> None:
    """Click a panel tab through the DOM: a page that is not in front may get no animation
    frames, and Playwright's actionability checks wait for frames."""
    page.wait_for_function(f"!!document.querySelector('[role=tab][title={name}]')", polling=250, timeout=T_MS)
    page.evaluate("""name => { const el = document.querySelector(`[role=tab][title=${name}]`);
        for (const t of ['pointerdown', 'mousedown', 'pointerup', 'mouseup', 'click'])
          el.dispatchEvent(new (t.startsWith('pointer') ? PointerEvent : MouseEvent)(
            t, {bubbles: true, cancelable: true, button: 0, isPrimary: true})); }""", name)


def wait_text(page, text: str) -> None:
    """Wait until the page shows ``text`` (polled by timer, not by animation frame)."""
    page.wait_for_function("t => document.body.innerText.includes(t)", arg=text, polling=250, timeout=T_MS)
