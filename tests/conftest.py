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



def pytest_collection_modifyitems(config, items):
    """Test files with browser tests first, then those with slow tests, the rest as
    collected. ``make test`` runs files on two xdist workers in this order
    (``--dist loadfile --no-loadscope-reorder``): the browser tests mostly wait on
    software WebGL, so the other worker computes beside them instead of both
    finishing on a long browser file at the end."""
    marks: dict = {}
    for it in items:
        marks.setdefault(it.path, set()).update(m.name for m in it.iter_markers())
    rank = {f: 0 if "browser" in m else 1 if "slow" in m else 2 for f, m in marks.items()}
    items.sort(key=lambda it: rank[it.path])  # stable: collection order within a rank and a file


_NICE = 10  # how far an xdist worker lowers itself for the tests that are not browser tests
_niced = False


def pytest_runtest_setup(item):
    """Under ``make test``'s xdist workers, a worker lowers its CPU priority (once: it cannot
    raise it again) when it starts a test without the browser mark. The other worker's
    headless Chromium then renders first: its software WebGL is what the browser tests'
    waits (bounded at ``browser_util.T``) wait for, while compute tests only take longer."""
    global _niced
    if not _niced and os.environ.get("PYTEST_XDIST_WORKER") and item.get_closest_marker("browser") is None:
        os.nice(_NICE)
        _niced = True

