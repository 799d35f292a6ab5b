"""Benchmark: the web viewer in headless Chromium, and the cost of reporting progress.

Measures, side by side in one run: how long the page takes from opening to the mesh drawn, for
spheres of about 20k and 200k triangles (software WebGL: SwiftShader, as on a machine without a
GPU); the error map's first computation for the larger mesh and a cached request; the live feed's
latency (a progress event reported in Python until the page shows it, through server-sent events);
and what one progress report costs a stage with nobody watching, with the terminal's sink, and with
the live feed. Medians of ``--runs``. Needs Debian's chromium and Playwright (``bash .ci/setup``).

    python benchmarks/viewer.py [--runs 5]
"""

from __future__ import annotations

import argparse
import io
import shutil
import statistics
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit_json, log

FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync"]


def _sphere(folder: Path, resolution: int, radius_m: float) -> int:
    import numpy as np
    import open3d as o3d

    from scanner.io.ply import write_ply
    s = o3d.geometry.TriangleMesh.create_sphere(radius=radius_m, resolution=resolution)
    s.compute_vertex_normals()
    v = np.asarray(s.vertices) + [0, 0, radius_m]
    write_ply(folder / "mesh.ply", v, np.asarray(s.triangles), np.asarray(s.vertex_normals))
    (folder / "demo.json").write_text("{}")
    big = o3d.geometry.TriangleMesh.create_sphere(radius=radius_m + 0.0005, resolution=60)
    write_ply(folder / "object_placed.ply", np.asarray(big.vertices) + [0, 0, radius_m], np.asarray(big.triangles))
    return len(s.triangles)


def _per_call_us(fn, calls: int = 20000) -> float:
    t0 = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - t0) / calls * 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    from scanner.progress.events import subscribed, task
    from scanner.progress.terminal import TerminalProgress
    from scanner.web.content import target_for
    from scanner.web.live import LiveFeed
    from scanner.web.server import ViewerServer

    result: dict = {"runs": args.runs}
    # Progress reports with nobody, the terminal (lines into a buffer), the live feed watching.
    with task("bench", "bench", total=None) as t:
        result["advance_us_unwatched"] = _per_call_us(t.advance)
    with subscribed(TerminalProgress(io.StringIO(), bars=False)), task("bench", "bench") as t:
        result["advance_us_terminal"] = _per_call_us(t.advance)
    with tempfile.TemporaryDirectory() as tmp, subscribed(LiveFeed(Path(tmp))), task("bench", "bench") as t:
        result["advance_us_live_feed"] = _per_call_us(t.advance)

    chromium = shutil.which("chromium")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        sync_playwright = None
    if chromium is None or sync_playwright is None:
        result["error"] = "needs Debian's chromium and playwright (bash .ci/setup)"
        emit_json(result)
        return 1
    with tempfile.TemporaryDirectory() as tmp, sync_playwright() as p:
        tmp = Path(tmp)
        context = p.chromium.launch_persistent_context(str(tmp / "profile"), executable_path=chromium, headless=True,
                                                       args=FLAGS, viewport={"width": 1280, "height": 800})
        for name, resolution in (("small", 71), ("large", 224)):      # 4 r (r - 1) triangles
            folder = tmp / name
            folder.mkdir()
            triangles = _sphere(folder, resolution, 0.05)
            with ViewerServer(target_for(folder)) as server:
                if name == "large":
                    t0 = time.perf_counter()
                    urllib.request.urlopen(server.url + "api/error/mesh.ply").read()
                    result["error_map_first_s"] = time.perf_counter() - t0
                    t0 = time.perf_counter()
                    urllib.request.urlopen(server.url + "api/error/mesh.ply").read()
                    result["error_map_cached_ms"] = (time.perf_counter() - t0) * 1e3
                times = []
                for _ in range(args.runs):
                    page = context.new_page()
                    t0 = time.perf_counter()
                    page.goto(server.url)
                    page.wait_for_function("() => document.body.dataset.mesh !== undefined", timeout=300_000)
                    times.append(time.perf_counter() - t0)
                    page.close()
                result[f"page_to_mesh_s_{name}"] = statistics.median(times)
                result[f"triangles_{name}"] = triangles
                log(name, triangles, "triangles:", [round(x, 2) for x in times])
        root = tmp / "live"
        root.mkdir()
        feed = LiveFeed(root, max_rate_hz=50)
        with ViewerServer(target_for(root, live=True), live=feed) as server, subscribed(feed), \
                task("capture", "capture", total=1000, unit="station") as bar:
            page = context.new_page()
            page.goto(server.url)
            page.wait_for_function("() => document.getElementById('live-panel').hidden === false")
            latencies = []
            for i in range(max(args.runs, 10)):
                time.sleep(0.05)
                t0 = time.perf_counter()
                bar.update(station=i)
                page.wait_for_function(f"() => document.getElementById('live-station').dataset.station === '{i}'",
                                       polling=5)
                latencies.append((time.perf_counter() - t0) * 1e3)
            result["live_latency_ms"] = statistics.median(latencies)
            page.close()
        context.close()
    emit_json(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
