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
