"""``scanner demo --view``: a real (small) demo watched live while it runs, then shown until Ctrl-C.

One run in a process of its own, on 160-pixel frames with the true calibration: its event stream, its
page in headless Chromium (the real vase drawn), its terminal lines, and Ctrl-C.
"""

import http.client
import json
import os
import re
import signal
import subprocess
import sys
import time

import pytest

from scanner.io.ply import read_ply
from scanner.web import assets
from tests.paths import ROOT
from tests.scanner.web.browser import Page, drawn_where_expected

pytestmark = [pytest.mark.slow, pytest.mark.skipif(assets.three_problem() is not None,
                                                   reason=f"{assets.three_problem()}: run 'bash .ci/setup'")]


@pytest.fixture(scope="module")
def live_demo(tmp_path_factory):
    """``scanner demo --view`` in a process of its own, watched through its event stream until it finishes."""
    out = tmp_path_factory.mktemp("live") / "demo"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "scanner.cli", "demo", "--out", str(out), "--views", "3",
                             "--camera-width", "160", "--true-calibration", "--view", "--no-browser"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    url, lines = None, []
    deadline = time.monotonic() + 120
    while url is None and time.monotonic() < deadline:
        line = proc.stderr.readline()
        if not line:
            break
        lines.append(line)
        m = re.search(r"live view: (http://127\.0\.0\.1:(\d+)/)", line)
        if m:
            url, port = m.group(1), int(m.group(2))
    assert url is not None, "".join(lines)
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
    conn.request("GET", "/live/events")
    response = conn.getresponse()
    snapshots = []
    while not snapshots or not snapshots[-1]["finished"]:
        line = response.fp.readline()
        if not line:
            break
        if line.startswith(b"data: "):
            snapshots.append(json.loads(line[6:]))
    conn.close()
    yield {"proc": proc, "url": url, "port": port, "out": out, "snapshots": snapshots, "stderr": lines}
    if proc.poll() is None:
        proc.kill()
        proc.wait()


def test_a_demo_is_watched_live_stage_by_stage(live_demo):
    snapshots = live_demo["snapshots"]
    assert snapshots[-1]["finished"] and snapshots[-1]["outcome"] == "finished"
    seen = {t["stage"] for s in snapshots for t in s["tasks"] + s["finished_tasks"]}
    assert {"capture", "range_scans", "fusion", "meshing", "evaluation"} <= seen
    stations = {t["info"].get("station") for s in snapshots for t in s["tasks"] if t["stage"] == "capture"}
    assert stations - {None}
    artifacts = snapshots[-1]["artifacts"]
    assert {"frame", "decoded_map", "points", "mesh"} <= set(artifacts)
    assert artifacts["points"]["count"] > 1000
    assert artifacts["mesh"]["path"] == "scan_gray/mesh.ply"
    # Snapshots came while it ran, not only at the end.
    assert len(snapshots) >= 4 and sum(not s["finished"] for s in snapshots) >= 3


def test_the_real_demo_mesh_is_drawn_in_the_browser(live_demo, browser):
    page = Page(browser, live_demo["url"])
    # The page replays the run's events: wait for the finished run's mesh, not a live one shown on the way.
    page.wait_for("() => document.body.dataset.finished === 'finished' && document.body.dataset.mesh === 'mesh.ply'")
    page.js("() => window.scannerViewer.ready")
    v = read_ply(live_demo["out"] / "mesh.ply").vertices
    bounds = page.js("() => window.scannerViewer.boundsMetres()")
    assert abs(bounds["max"][2] - v[:, 2].max()) < 1e-6, (bounds, v.min(axis=0), v.max(axis=0))
    page.js("() => window.scannerViewer.setView('default')")
    inside, outside = drawn_where_expected(page, v.min(axis=0), v.max(axis=0))
    # The vase fills much of its bounding box's projection (less than a box would), nothing outside it.
    assert inside > 0.3 and outside < 0.002, (inside, outside)
    assert page.outside == [] and page.errors == []
    page.close()


def test_ctrl_c_stops_the_finished_view(live_demo):
    proc, port = live_demo["proc"], live_demo["port"]
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    conn.request("GET", "/api/info")
    info = json.loads(conn.getresponse().read())
    conn.close()
    assert info["kind"] == "demo" and info["live"] and info["meshes"][0]["path"] == "mesh.ply"
    assert proc.poll() is None                   # still serving the result
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    err = "".join(live_demo["stderr"]) + err
    assert proc.returncode == 0 and "viewer stopped" in err and "Traceback" not in err
    # Without a terminal, each stage printed a line of progress.
    for label in ("capture (gray)", "range scans (gray)", "fusing the views", "meshing",
                  "accuracy against the ground truth"):
        assert re.search(re.escape(label) + r".*done in", err), label
