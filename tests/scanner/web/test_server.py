"""The viewer's server over HTTP: what it shows, what it refuses, and the live feed's event stream."""

import http.client
import json
import socket
import threading
import time

import numpy as np
import pytest

from calibration.errors import ScannerError
from scanner.progress.events import artifact, note, subscribed, task
from scanner.web import assets
from scanner.web.content import mesh_units, target_for
from scanner.web.live import LiveFeed
from scanner.web.server import ViewerServer
from tests.scanner.web.helpers import TRUTH_OFFSET_M, box_mesh, make_demo_folder, write_glb, write_obj, write_stl_mm

pytestmark = pytest.mark.skipif(assets.three_problem() is not None,
                                reason=f"{assets.three_problem()}: run 'bash .ci/setup'")


def _get(server, path, headers=None, *, host=None):
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
    conn.putrequest("GET", path, skip_host=True, skip_accept_encoding=True)
    conn.putheader("Host", f"127.0.0.1:{server.port}" if host is None else host)
    for k, v in (headers or {}).items():
        conn.putheader(k, v)
    conn.endheaders()
    r = conn.getresponse()
    body = r.read()
    conn.close()
    return r.status, dict(r.getheaders()), body


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    root = make_demo_folder(tmp_path_factory.mktemp("web") / "demo")
    (root.parent / "secret.txt").write_text("outside")
    with ViewerServer(target_for(root)) as server:
        yield root, server


def test_the_page_and_three_js_are_served(demo):
    _, server = demo
    status, headers, body = _get(server, "/")
    assert status == 200 and b'type="importmap"' in body
    csp = headers["Content-Security-Policy"]
    assert "script-src 'self' 'sha256-" in csp and "connect-src 'self'" in csp and "unsafe" not in csp
    assert headers["X-Content-Type-Options"] == "nosniff"
    status, headers, body = _get(server, "/vendor/three/build/three.module.js")
    assert status == 200 and headers["Content-Type"].startswith("text/javascript") and len(body) > 100_000
    status, _, body = _get(server, "/vendor/three/LICENSE")
    assert status == 200 and b"MIT License" in body


def test_the_socket_listens_on_loopback_only(demo):
    _, server = demo
    assert server._httpd.server_address[0] == "127.0.0.1"
    other = [a for a in {i[4][0] for i in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET)}
             if not a.startswith("127.")]
    for address in other:       # the machine's other addresses do not answer
        with pytest.raises(OSError):
            socket.create_connection((address, server.port), timeout=1).close()


def test_a_demo_is_described_with_its_meshes_report_and_session(demo):
    root, server = demo
    status, _, body = _get(server, "/api/info")
    info = json.loads(body)
    assert status == 200 and info["kind"] == "demo" and info["truth"] == "object_placed.ply"
    assert info["meshes"][0] == {"path": "mesh.ply", "label": "reconstruction", "role": "reconstruction",
                                 "units": "m", "bytes": (root / "mesh.ply").stat().st_size}
    session = info["sessions"][0]
    assert [s["captured"] for s in session["stations"]] == [True, False]
    first = session["stations"][0]
    assert first["frame"] == "scan_gray/frames/station_000/000_white.png" and first["pose_source"] == "turntable angle"
    # The camera of the 180-degree view stands opposite the first one in the object's frame.
    p0, p1 = (np.array(s["pose"])[:3, 3] for s in session["stations"])
    assert np.allclose(p0[:2], -p1[:2], atol=1e-9) and np.linalg.norm(p0[:2]) > 0.1
    status, headers, body = _get(server, "/api/thumb/" + first["frame"])
    assert status == 200 and headers["Content-Type"] == "image/png" and body[:4] == b"\x89PNG"


def test_the_error_map_is_each_vertex_distance_to_the_truth(demo):
    _, server = demo
    status, _, body = _get(server, "/api/error/mesh.ply")
    d = np.frombuffer(body, "<f4")
    # The truth is the box grown by 0.5 mm on every side: every vertex is 0.5 mm inside it.
    assert status == 200 and len(d) == 24 and np.allclose(d, TRUTH_OFFSET_M, atol=2e-6)


@pytest.mark.parametrize("path", [
    "/files/../secret.txt", "/files/%2e%2e/secret.txt", "/files/..%2fsecret.txt", "/files/%2e%2e%2fsecret.txt",
    "/files//etc/passwd", "/files/%2Fetc%2Fpasswd", "/static/../../../../etc/passwd",
    "/vendor/three/../../paths.py", "/api/thumb/../secret.txt", "/api/error/..%2f..%2fsecret.txt",
])
def test_paths_out_of_the_folder_are_refused(demo, path):
    status, _, body = _get(demo[1], path)
    assert status in (400, 403, 404) and b"outside" not in body


def test_requests_for_another_host_are_refused(demo):
    _, server = demo
    for host in ("evil.example", f"evil.example:{server.port}", f"127.0.0.1.evil.example:{server.port}", ""):
        status, _, _ = _get(server, "/api/info", host=host)
        assert status == 403, host
    assert _get(server, "/api/info", host=f"localhost:{server.port}")[0] == 200


def test_other_origins_are_refused_on_the_api(demo):
    _, server = demo
    assert _get(server, "/api/info", {"Origin": "http://evil.example"})[0] == 403
    assert _get(server, "/files/mesh.ply", {"Origin": "null"})[0] == 403
    assert _get(server, "/api/info", {"Sec-Fetch-Site": "cross-site"})[0] == 403
    assert _get(server, "/api/info", {"Origin": f"http://127.0.0.1:{server.port}"})[0] == 200
    assert _get(server, "/live/state")[0] == 404          # nothing runs in this viewer


def test_a_mesh_file_alone_serves_only_itself(tmp_path):
    v, t, _ = box_mesh()
    write_stl_mm(tmp_path / "box.stl", v, t)
    (tmp_path / "other.txt").write_text("private")
    with ViewerServer(target_for(tmp_path / "box.stl")) as server:
        info = json.loads(_get(server, "/api/info")[2])
        assert info["kind"] == "mesh" and info["meshes"][0]["units"] == "mm"
        assert _get(server, "/files/box.stl")[0] == 200
        assert _get(server, "/files/other.txt")[0] == 404


def test_units_recorded_by_each_format(tmp_path):
    v, t, _ = box_mesh()
    write_obj(tmp_path / "a.obj", v, t)
    write_glb(tmp_path / "a.glb", v, t)
    write_stl_mm(tmp_path / "a.stl", v, t)
    (tmp_path / "b.stl").write_bytes(b"\0" * 84)
    assert [mesh_units(tmp_path / n) for n in ("a.obj", "a.glb", "a.stl", "b.stl")] == ["m", "m", "mm", None]


def test_what_cannot_be_viewed_is_a_clear_error(tmp_path):
    (tmp_path / "notes.txt").write_text("x")
    for path, words in ((tmp_path / "missing", "does not exist"), (tmp_path / "notes.txt", "not a mesh"),
                        (tmp_path, "neither a scan session")):
        with pytest.raises(ScannerError, match=words):
            target_for(path)


def test_missing_three_js_says_how_to_install_it(tmp_path):
    with pytest.raises(ScannerError, match=r"three.js is not installed .*scanner.web.assets"):
        assets.require_three(tmp_path / "three")


def _read_events(server, until, headers=None, timeout_s=10.0):
    """The server-sent events' data, parsed, up to the first for which ``until(event)`` holds."""
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=timeout_s)
    conn.request("GET", "/live/events", headers=headers or {})
    r = conn.getresponse()
    events = []
    if r.status == 200:
        while not events or not until(events[-1]):
            line = r.fp.readline()
            if line.startswith(b"data: "):
                events.append(json.loads(line[6:]))
    conn.close()
    return r.status, events


def test_live_events_stream_the_progress_of_a_run(tmp_path):
    root = tmp_path / "run"
    root.mkdir()
    v, t, n = box_mesh()
    from scanner.io.ply import write_ply
    feed = LiveFeed(root, max_rate_hz=50)
    with ViewerServer(target_for(root, live=True), live=feed) as server, subscribed(feed):
        status, first = _read_events(server, lambda e: True)
        assert status == 200 and first[0]["tasks"] == [] and not first[0]["finished"]
        got = {}
        reader = threading.Thread(target=lambda: got.update(zip(("status", "events"),
                                                                 _read_events(server, lambda e: e["finished"]))))
        reader.start()
        time.sleep(0.2)
        with task("capture", "capture (gray)", total=2, unit="station") as bar:
            bar.update(station=0, angle_deg=0.0)
            artifact("frame", lambda: np.full((48, 64), 200, np.uint8), station=0)
            bar.advance()
            time.sleep(0.05)
            with task("range_scans", "range scans (gray)", total=1, unit="scan") as scans:
                artifact("decoded_map", lambda: np.zeros((48, 64, 3), np.uint8))
                artifact("points", lambda: np.ones((500, 3), np.float32))
                scans.advance()
            note("reconstructing again with the true calibration")
            write_ply(root / "mesh.ply", v, t, n)
            artifact("mesh", lambda: root / "mesh.ply")
            artifact("mesh", lambda: tmp_path / "outside.ply")          # not under the folder: not offered
        feed.finish()
        reader.join(10)
        events = got["events"]
        assert got["status"] == 200 and len(events) >= 2
        last = events[-1]
        assert last["finished"] and last["outcome"] == "finished"
        assert last["artifacts"]["mesh"]["path"] == "mesh.ply" and last["artifacts"]["points"]["count"] == 500
        assert any(t["label"] == "capture (gray)" and t["info"].get("station") == 0
                   for e in events for t in e["tasks"])
        assert "reconstructing again with the true calibration" in last["notes"]
        status, _headers, png = _get(server, "/live/frame.png")
        assert status == 200 and png[:4] == b"\x89PNG"
        assert len(_get(server, "/live/points.bin")[2]) == 500 * 12
        info = json.loads(_get(server, "/api/info")[2])
        assert info["live"] and info["kind"] == "folder"
        assert _read_events(server, lambda e: True, {"Origin": "http://evil.example"})[0] == 403
