"""The ``browser`` fixture: Debian's Chromium, headless, driven by Playwright (skips, saying why, without it)."""

import tempfile

import pytest

from scanner.web import assets
from tests.scanner.web.browser import CHROMIUM, FLAGS


@pytest.fixture(scope="module")
def browser():
    if CHROMIUM is None:
        pytest.skip("Debian's chromium is not installed ('bash .ci/setup' installs it with apt-get; where apt "
                    "cannot, the viewer's browser tests cannot run)")
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install -e '.[test]')")
    if assets.three_problem():
        pytest.skip(f"{assets.three_problem()}: run 'bash .ci/setup'")
    with sync_api.sync_playwright() as p, tempfile.TemporaryDirectory() as profile:
        context = p.chromium.launch_persistent_context(profile, executable_path=CHROMIUM, headless=True, args=FLAGS,
                                                       viewport={"width": 1200, "height": 800})
        yield context
        context.close()
