"""Fixtures shared across test files."""
from __future__ import annotations

import os

import pytest


@pytest.fixture(scope="module")
def browser():
    """Headless Debian Chromium driven by Playwright (``make setup`` installs both)."""
    from playwright.sync_api import sync_playwright

    from browser_util import ARGS, CHROMIUM

    if not os.path.exists(CHROMIUM):
        pytest.fail(f"{CHROMIUM} is missing: run `make setup` (it installs Debian's chromium)")
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=ARGS)
        yield b
        b.close()


# numba compiles each kernel the first time any process calls it and caches it beside its
# module; in a fresh clone that is ~5 minutes of the suite, paid one kernel at a time by
# whichever test (or server worker, or CLI subprocess) gets there first while the other core
# mostly waits. A background warm-up (``compute.warmup``: the whole pipeline once on a small
# section) at the lowest priority fills that cache on idle cycles; the tests themselves are
# unchanged and load whatever it has cached by the time they need it.
_PRECOMPILE: list = []


def pytest_sessionstart(session):
    import subprocess
    import sys

    code = ("import os, signal, sys; os.nice(19); signal.signal(signal.SIGTERM, lambda *a: sys.exit(0)); "
            "from compute.warmup import warm_up; warm_up()")  # a terminate still removes its temp folder
    _PRECOMPILE.append(subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL,
                                        stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL))


def pytest_sessionfinish(session, exitstatus):
    for p in _PRECOMPILE:
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(10)
            except Exception:  # noqa: BLE001 - a stuck warm-up must not fail the run
                p.kill()
