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

# the events of a mouse click, dispatched on the element found by the expression FIND
_DISPATCH = """el => { for (const t of ['pointerdown', 'mousedown', 'pointerup', 'mouseup', 'click'])
  el.dispatchEvent(new (t.startsWith('pointer') ? PointerEvent : MouseEvent)(
    t, {bubbles: true, cancelable: true, button: 0, isPrimary: true})); }"""


def _dom_click(page, find: str, arg) -> None:
    """Wait (polled by timer) until ``find`` (a JS expression of ``arg``) gives an element,
    then click it through the DOM. A page that is not in front, or busy rendering with
    software WebGL, may get no animation frames for a while, and Playwright's own click
    waits for frames (its actionability checks, then the navigations a click may start)."""
    page.wait_for_function(f"arg => !!({find})", arg=arg, polling=250, timeout=T_MS)
    page.evaluate(f"arg => ({_DISPATCH})({find})", arg)


def open_tab(page, name: str) -> None:
    """Click the panel tab titled ``name``."""
    _dom_click(page, "document.querySelector(`[role=tab][title=${arg}]`)", name)


def click_button(page, label: str) -> None:
    """Click the (one) button whose text is ``label``."""
    _dom_click(page, "[...document.querySelectorAll('button')].find(b => b.innerText.trim() === arg)", label)


def wait_text(page, text: str) -> None:
    """Wait until the page shows ``text`` (polled by timer, not by animation frame)."""
    page.wait_for_function("t => document.body.innerText.includes(t)", arg=text, polling=250, timeout=T_MS)
