"""The viewer in headless Chromium (Debian's package, driven by Playwright), with the network blocked.

The Done-when of issue 13: ``scanner view`` started on a demo folder; from the screenshot, the mesh is
drawn where it should be; from the page, the distance tool reads a known distance within 0.1 mm. The
folder is made here around a box of known size (tests.scanner.web.helpers); the end-to-end run of
``scanner demo --view`` (tests/scanner/commands/test_cli_view.py) shows a real demo's mesh the same way.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys

import numpy as np
import pytest

from scanner.progress.events import artifact, subscribed, task
from scanner.web.content import target_for
from scanner.web.live import LiveFeed
from scanner.web.server import ViewerServer
from tests.paths import ROOT
from tests.scanner.web.browser import Page, _object_pixels, drawn_where_expected
from tests.scanner.web.helpers import (
    BOX_M,
    TRUTH_OFFSET_M,
    box_mesh,
    make_demo_folder,
    write_coloured_ply,
    write_glb,
    write_obj,
    write_stl_mm,
)


@pytest.fixture(scope="module")
def demo_server(tmp_path_factory, browser):
    """``scanner view DEMO --no-browser`` in its own process; its address, read from what it prints."""
    root = make_demo_folder(tmp_path_factory.mktemp("browser") / "demo")
    proc = subprocess.Popen([sys.executable, "-m", "scanner.cli", "view", str(root), "--no-browser"],
                            stderr=subprocess.PIPE, text=True, env=dict(os.environ, PYTHONPATH=str(ROOT)), cwd=ROOT)
    line = proc.stderr.readline()
    m = re.search(r"(http://127\.0\.0\.1:\d+/)", line)
    assert m, line + proc.stderr.read() if proc.poll() is not None else line
    yield type("Server", (), {"url": m.group(1)})
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=30) == 0 and "viewer stopped" in proc.stderr.read()


def test_the_demo_mesh_is_drawn_where_it_should_be(browser, demo_server):
    page = Page(browser, demo_server.url)
    page.wait_for_mesh()
    page.js("() => window.scannerViewer.setView('default')")
    inside, outside = drawn_where_expected(page, (-BOX_M[0] / 2, -BOX_M[1] / 2, 0), (BOX_M[0] / 2, BOX_M[1] / 2, BOX_M[2]))
    # The box covers most of its projected bounds, and nothing is drawn away from them.
    assert inside > 0.6 and outside < 0.002
    assert page.outside == [] and page.errors == []
    assert page.js("() => document.querySelector('#scalebar .label').textContent").endswith(" mm")
    page.close()


def test_the_distance_tool_reads_a_known_distance(browser, demo_server):
    page = Page(browser, demo_server.url)
    page.wait_for_mesh()
    page.js("() => window.scannerViewer.setView('front')")
    page.page.click("#measure")
    # Two points on the box's front face (y = -20 mm), 40 mm apart across and 30 mm up: 50 mm.
    y = -BOX_M[1] / 2
    a, b = [-0.020, y, 0.020], [0.020, y, 0.050]
    for p in (a, b):
        s = page.js("(p) => window.scannerViewer.toScreen(p)", p)
        page.page.mouse.click(s["x"], s["y"])
    page.wait_for("() => document.getElementById('distance').dataset.mm !== ''")
    text = page.js("() => document.getElementById('distance').textContent")
    assert text.endswith(" mm") and abs(float(text.split()[0]) - 50.0) <= 0.1, text
    picked = page.js("() => window.scannerViewer.measurement()")
    assert np.allclose(picked["a"], a, atol=1e-4) and np.allclose(picked["b"], b, atol=1e-4)
    # A third click starts a new measurement.
    s = page.js("(p) => window.scannerViewer.toScreen(p)", [0.0, y, 0.040])
    page.page.mouse.click(s["x"], s["y"])
    assert page.js("() => document.getElementById('readout').hidden")
    assert page.outside == [] and page.errors == []
    page.close()


def test_the_error_map_colours_the_mesh_against_the_truth(browser, demo_server):
    page = Page(browser, demo_server.url)
    page.wait_for_mesh()
    before = page.screenshot()
    page.page.select_option("#shading", "error")
    page.wait_for("() => document.getElementById('legend').dataset.medianMm !== undefined")
    assert abs(float(page.js("() => document.getElementById('legend').dataset.medianMm")) - 1000 * TRUTH_OFFSET_M) < 0.01
    page.js("() => window.scannerViewer.viewer.view.renderNow()")
    after = page.screenshot()
    obj = _object_pixels(after)
    colour = after[obj].astype(int)
    # Grey lit shading before; the error ramp's colours (far from grey) after.
    assert np.median(np.ptp(colour, axis=1)) > 40 > np.median(np.ptp(before[_object_pixels(before)].astype(int), axis=1))
    assert page.outside == [] and page.errors == []
    page.close()


@pytest.mark.parametrize("name", ["box.stl", "box.obj", "box.glb", "colour.ply"])
def test_each_format_is_drawn_at_its_true_size(browser, tmp_path, name):
    v, t, _ = box_mesh()
    path = tmp_path / name
    {"box.stl": write_stl_mm, "box.obj": write_obj, "box.glb": write_glb}.get(
        name, lambda p, v, t: write_coloured_ply(p, v, t, [(220, 30, 30)] * len(v)))(path, v, t)
    with ViewerServer(target_for(path)) as server:
        page = Page(browser, server.url)
        page.wait_for_mesh()
        bounds = page.js("() => window.scannerViewer.boundsMetres()")
        assert np.allclose(bounds["min"], v.min(axis=0), atol=1e-6) and np.allclose(bounds["max"], v.max(axis=0), atol=1e-6)
        if name == "colour.ply":
            assert page.js("() => document.getElementById('shading').value") == "colour"
            image = page.screenshot()
            red = image[_object_pixels(image)].astype(int)
            assert np.median(red[:, 0] - red[:, 1]) > 60          # the vertices' red, lit
        assert page.outside == [] and page.errors == []
        page.close()


def test_the_live_page_follows_a_run_without_reloading(browser, tmp_path):
    root = tmp_path / "run"
    root.mkdir()
    feed = LiveFeed(root, max_rate_hz=20)
    with ViewerServer(target_for(root, live=True), live=feed) as server, subscribed(feed):
        page = Page(browser, server.url)
        page.wait_for("() => window.scannerViewer && document.getElementById('live-panel').hidden === false")
        page.js("() => { window.notReloaded = true; }")
        with task("capture", "capture (gray)", total=4, unit="station") as bar:
            for i in range(2):
                bar.update(station=i, angle_deg=90.0 * i)
                artifact("frame", lambda: np.full((48, 64), 180, np.uint8), station=i)
                bar.advance()
            page.wait_for("() => document.getElementById('live-station').dataset.station === '1'")
            assert "capture (gray): 2/4" in page.js("() => document.getElementById('live-tasks').textContent")
            page.wait_for("() => document.getElementById('live-frame').naturalWidth > 0")
            ring = np.stack([np.cos(np.linspace(0, 6.28, 2000)) * 0.05, np.sin(np.linspace(0, 6.28, 2000)) * 0.05,
                             np.linspace(0, 0.1, 2000)], axis=1).astype(np.float32)
            artifact("points", lambda: ring)
            page.wait_for("() => document.getElementById('live-model').dataset.points === '2000'")
        v, t, n = box_mesh()
        from scanner.io.ply import write_ply
        write_ply(root / "mesh.ply", v, t, n)
        artifact("mesh", lambda: root / "mesh.ply")
        page.wait_for("() => document.body.dataset.mesh === 'mesh.ply'")
        feed.finish()
        page.wait_for("() => document.body.dataset.finished === 'finished'")
        assert page.js("() => window.notReloaded") is True
        assert page.outside == [] and page.errors == []
        page.close()
