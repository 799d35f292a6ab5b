"""The viewer's server under attack: generated escape paths, raw request lines, and other origins on every
live endpoint (the cases ``test_paths`` and ``test_server`` list one by one are not repeated here).

Any web page the person visits can make their browser send requests to the viewer, and anything on
the machine can connect to it; so: no path may name a file outside the served folder, however it is
encoded; the live progress and the API answer only to this server's own origin; and no request, however
malformed, prints a traceback or stops the server.
"""

from __future__ import annotations

import http.client
import os
import socket
import tempfile
from pathlib import Path
from urllib.parse import quote, unquote

import pytest

from scanner.web import assets
from scanner.web.content import target_for
from scanner.web.live import LiveFeed
from scanner.web.paths import Refused, resolve_under
from scanner.web.server import ViewerServer
from tests.scanner.web.helpers import make_demo_folder

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

needs_three = pytest.mark.skipif(assets.three_problem() is not None,
                                 reason=f"{assets.three_problem()}: run 'bash .ci/setup'")

#: What the files outside the served folder hold: it must never appear in an answer.
SECRET = "TOP-SECRET-5ec"

#: Pieces of paths that attacks are made of; real names of the tree below among them.
_TOKENS = ["..", ".", "", "/", "\\", "%2e", "%2E", "%2e%2e", ".%2e", "%2f", "%2F", "%5c", "%00", "\x00", "%252e",
           "%252f", "%25", "%c0%ae", "%c0%af", "%e0%80%ae", "~", "C:", "//", "secret.txt", "served", "mesh.ply",
           "inner", "link_out", "dir_out", "link_in.ply", "report.json", "a" * 300, "%", "%zz", "?", "#", ";"]


def _tree(base: Path) -> Path:
    root = base / "served"
    (root / "inner").mkdir(parents=True)
    (root / "mesh.ply").write_bytes(b"ply")
    (root / "inner" / "report.json").write_text("{}")
    (base / "secret.txt").write_text(SECRET)
    (base / "outside_dir").mkdir()
    (base / "outside_dir" / "secret.txt").write_text(SECRET)
    os.symlink(base / "secret.txt", root / "link_out")
    os.symlink(base / "outside_dir", root / "dir_out")           # a folder leading out
    os.symlink(root / "mesh.ply", root / "link_in.ply")
    return root


_BASE = tempfile.TemporaryDirectory()
_ROOT = _tree(Path(_BASE.name))


@given(pieces=st.lists(st.sampled_from(_TOKENS), min_size=1, max_size=8), join=st.sampled_from(["/", ""]))
def test_no_generated_path_names_a_file_outside_the_folder(pieces, join):
    encoded = join.join(pieces)
    try:
        path = resolve_under(_ROOT, encoded)
    except Refused as e:
        assert e.status in (400, 403, 404)
        return
    real_root = _ROOT.resolve()
    assert path.is_file() and path.is_relative_to(real_root) and path.read_bytes() != SECRET.encode()
    text = unquote(encoded)
    assert ".." not in text.split("/") and "\\" not in text and "\x00" not in text


def test_a_folder_link_leading_out_is_refused_and_one_inside_is_served():
    with pytest.raises(Refused) as e:
        resolve_under(_ROOT, "dir_out/secret.txt")
    assert e.value.status == 403
    assert resolve_under(_ROOT, quote("inner/report.json")).name == "report.json"


def test_very_long_and_deep_paths_are_refused_cleanly():
    for encoded in ("a" * 5000, "/".join(["a"] * 3000), "inner/" + "x" * 255 + ".json", "%41" * 4000):
        with pytest.raises(Refused):
            resolve_under(_ROOT, encoded)


def _raw(port: int, request: bytes) -> bytes:
    """The server's whole answer to ``request`` sent as raw bytes."""
    chunks = []
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        try:
            s.sendall(request)
            s.shutdown(socket.SHUT_WR)
        except OSError:             # the server answered and closed before reading it all (e.g. 414)
            pass
        try:
            while chunk := s.recv(65536):
                chunks.append(chunk)
        except ConnectionResetError:
            pass
    return b"".join(chunks)


def _status(answer: bytes) -> int:
    return int(answer.split(b" ", 2)[1]) if answer.startswith(b"HTTP/") else 0


@pytest.fixture(scope="module")
def live(tmp_path_factory):
    root = make_demo_folder(tmp_path_factory.mktemp("web_security") / "run")
    (root.parent / "secret.txt").write_text(SECRET)
    os.symlink(root.parent, root / "up")
    feed = LiveFeed(root, max_rate_hz=50)
    with ViewerServer(target_for(root, live=True), live=feed) as server:
        yield root, server, feed


def _get(server, path, headers):
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
    conn.putrequest("GET", path, skip_host=True, skip_accept_encoding=True)
    for k, v in headers.items():
        conn.putheader(k, v)
    conn.endheaders()
    r = conn.getresponse()
    body = r.read()
    conn.close()
    return r.status, body


_LIVE = ["/live/state", "/live/events", "/live/frame.png", "/live/decoded_map.png", "/live/points.bin", "/api/info",
         "/files/mesh.ply", "/api/thumb/scan_gray/frames/station_000/000_white.png"]


@needs_three
@pytest.mark.parametrize("path", _LIVE)
def test_other_origins_are_refused_on_every_live_and_api_endpoint(live, path):
    _, server, _ = live
    own = f"127.0.0.1:{server.port}"
    refused = [{"Host": own, "Origin": "http://evil.example"}, {"Host": own, "Origin": "null"},
               {"Host": own, "Origin": f"http://127.0.0.1:{server.port + 1}"},
               {"Host": own, "Origin": f"http://localhost:{server.port}.evil.example"},
               {"Host": own, "Origin": f"https://127.0.0.1:{server.port}"},
               {"Host": own, "Sec-Fetch-Site": "cross-site"}, {"Host": own, "Sec-Fetch-Site": "same-site"},
               {"Host": f"evil.example:{server.port}"}, {"Host": f"127.0.0.1:{server.port}@evil.example"}, {}]
    for headers in refused:
        status, body = _get(server, path, headers)
        assert status == 403, (headers, status)
        assert SECRET.encode() not in body
    if path not in ("/live/events", "/live/frame.png", "/live/decoded_map.png"):   # (no frame has been shown yet)
        status, _ = _get(server, path, {"Host": own, "Origin": f"http://localhost:{server.port}",
                                        "Sec-Fetch-Site": "same-origin"})
        assert status == 200, path


@needs_three
@pytest.mark.parametrize("line", [
    b"GET http://evil.example/files/../secret.txt HTTP/1.1", b"GET /files/up/secret.txt HTTP/1.1",
    b"GET /files/..\\secret.txt HTTP/1.1", b"GET /files/%252e%252e/secret.txt HTTP/1.1",
    b"GET /files/%2e%2e%2fsecret.txt HTTP/1.1", b"GET /files/\x00/../secret.txt HTTP/1.1",
    b"GET /files/" + b"a/" * 20000 + b" HTTP/1.1", b"GET /files/" + b"%2e" * 30000 + b" HTTP/1.1",
    b"GET //files/../../secret.txt HTTP/1.1", b"GET /files/../secret.txt?x=/../ HTTP/1.1",
    b"GET /api/error/..%5c..%5csecret.txt HTTP/1.1", b"GET /static/%2e%2e/%2e%2e/paths.py HTTP/1.1",
    b"POST /files/mesh.ply HTTP/1.1", b"PUT /files/new.txt HTTP/1.1", b"DELETE /files/mesh.ply HTTP/1.1",
    b"GET /files/mesh.ply HTTP/9.9", b"\xff\xfe GARBAGE", b"GET",
])
def test_raw_requests_never_reach_outside_or_break_the_server(live, line, capfd):
    root, server, _ = live
    answer = _raw(server.port, line + f"\r\nHost: 127.0.0.1:{server.port}\r\n\r\n".encode())
    assert SECRET.encode() not in answer
    assert _status(answer) in (0, 400, 403, 404, 405, 414, 431, 501, 505), answer[:200]
    assert (root / "mesh.ply").is_file() and not (root / "new.txt").exists()
    assert _get(server, "/api/info", {"Host": f"127.0.0.1:{server.port}"})[0] == 200      # still serving
    assert "Traceback" not in capfd.readouterr().err


@needs_three
def test_a_damaged_file_in_the_folder_is_an_error_answer_not_a_traceback(live, capfd):
    root, server, _ = live
    scans = root / "scan_gray" / "scans"
    scans.mkdir(exist_ok=True)
    (scans / "station_000.npz").write_bytes(b"PK\x03\x04 not a zip")
    (root / "broken.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 99\nend_header\n1 2")
    (root / "broken.png").write_bytes(b"\x89PNG\r\n\x1a\n broken")
    own = {"Host": f"127.0.0.1:{server.port}"}
    for path in ("/api/depth/scan_gray/scans/station_000.npz", "/api/error/broken.ply", "/api/thumb/broken.png"):
        status, body = _get(server, path, own)
        assert status in (404, 500), (path, status)
    assert _get(server, "/api/info", own)[0] == 200
    assert "Traceback" not in capfd.readouterr().err


def test_the_server_cannot_be_told_to_listen_elsewhere():
    import inspect

    from scanner.commands import view
    assert "host" not in inspect.signature(ViewerServer).parameters
    assert "--host" not in inspect.getsource(view) and "--bind" not in inspect.getsource(view)
