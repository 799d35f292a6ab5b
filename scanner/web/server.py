"""The viewer's HTTP server: standard library only, on 127.0.0.1, serving one folder and the page.

:mod:`http.server` in a thread is enough for one person's browser on the same machine (a page,
a few meshes, one event stream), and adds no dependency; a framework would add one for nothing
this needs. Routes (GET only):

=============================  ===============================================================
``/``                          the page (``static/index.html``)
``/static/…``, ``/vendor/…``   the page's scripts and the shipped three.js
``/api/info``                  what is shown (:func:`scanner.web.content.describe`)
``/files/…``                   a file of the served folder (a mesh, ``report.json``, a figure)
``/api/thumb/…``               a camera frame of the folder, shrunk to PNG
``/api/depth/…``               a range scan (``.npz``) of the folder as a depth picture
``/api/error/…``               per-vertex distance of a PLY mesh to the ground truth, float32
``/live/events``               server-sent events: snapshots of :class:`scanner.web.live.LiveFeed`
``/live/state``, ``/live/…``   the latest snapshot, frame, decoded map and points
=============================  ===============================================================

Security, since any web page the person visits can make their browser send requests here:
the socket is bound to 127.0.0.1 only; every request must name this server in ``Host``
(``127.0.0.1:PORT`` or ``localhost:PORT``), which defeats DNS rebinding; the API and live
endpoints refuse requests whose ``Origin`` is another site, or whose ``Sec-Fetch-Site`` says
cross-site; files come only through :func:`scanner.web.paths.resolve_under` (nothing outside
the folder, no ``..``, no encoded separators, no symbolic link leading out); responses carry
``nosniff``, no-referrer, same-origin resource policy, and the page a content security policy
that allows scripts from this server only.
"""

from __future__ import annotations

import base64
import hashlib
import json
import logging
import re
import shutil
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Self
from urllib.parse import parse_qs, urlsplit

import cv2
import numpy as np

from calibration.errors import ScannerError
from scanner.web import content
from scanner.web.assets import STATIC, THREE_VERSION, VENDOR, require_three
from scanner.web.live import LiveFeed
from scanner.web.paths import Refused, resolve_under

log = logging.getLogger(__name__)

HOST = "127.0.0.1"
THUMB_WIDTH = 320
_TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
          ".css": "text/css; charset=utf-8", ".json": "application/json", ".png": "image/png",
          ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".svg": "image/svg+xml", ".txt": "text/plain; charset=utf-8",
          ".ply": "application/octet-stream", ".stl": "model/stl", ".obj": "text/plain; charset=utf-8",
          ".mtl": "text/plain; charset=utf-8", ".glb": "model/gltf-binary"}
_IMPORTMAP = re.compile(r'<script type="importmap">(.*?)</script>', re.DOTALL)


def _page() -> tuple[bytes, str]:
    """The page and its content security policy (the inline import map allowed by its hash)."""
    html = (STATIC / "index.html").read_text()
    m = _IMPORTMAP.search(html)
    digest = base64.b64encode(hashlib.sha256(m.group(1).encode()).digest()).decode() if m else ""
    csp = (f"default-src 'self'; script-src 'self' 'sha256-{digest}'; style-src 'self'; img-src 'self' blob: data:; "
           f"connect-src 'self'; object-src 'none'; base-uri 'none'; frame-ancestors 'none'; form-action 'none'")
    return html.encode(), csp


class _Server(ThreadingHTTPServer):
    daemon_threads = True
    allow_reuse_address = False

    def __init__(self, viewer: ViewerServer, port: int) -> None:
        self.viewer = viewer
        super().__init__((HOST, port), _Handler)


class _Handler(BaseHTTPRequestHandler):
    server: _Server
    server_version = "scanner-viewer"
    sys_version = ""

    def log_message(self, format: str, *args) -> None:
        log.debug("%s %s", self.address_string(), format % args)

    # --- checks ----------------------------------------------------------------------------------
    def _origins(self) -> set[str]:
        port = self.server.server_address[1]
        return {f"http://{HOST}:{port}", f"http://localhost:{port}"}

    def _check_request(self, route: str) -> None:
        port = self.server.server_address[1]
        if self.headers.get("Host", "") not in (f"{HOST}:{port}", f"localhost:{port}"):
            raise Refused(403, "this server answers only to its own address (Host header)")
        if route in ("api", "live", "files"):
            origin = self.headers.get("Origin")
            if origin is not None and origin not in self._origins():
                raise Refused(403, "requests from other origins are refused")
            if self.headers.get("Sec-Fetch-Site", "same-origin") not in ("same-origin", "none"):
                raise Refused(403, "cross-site requests are refused")

    # --- responses -------------------------------------------------------------------------------
    def _headers(self, status: int, ctype: str, length: int | None = None, *, csp: str | None = None,
                 cache: str = "no-store") -> None:
        self.send_response(status)
        self.send_header("Content-Type", ctype)
        if length is not None:
            self.send_header("Content-Length", str(length))
        self.send_header("Cache-Control", cache)
        self.send_header("X-Content-Type-Options", "nosniff")
        self.send_header("Referrer-Policy", "no-referrer")
        self.send_header("Cross-Origin-Resource-Policy", "same-origin")
        self.send_header("X-Frame-Options", "DENY")
        if csp:
            self.send_header("Content-Security-Policy", csp)
        self.end_headers()

    def _send(self, data: bytes, ctype: str, *, status: int = 200, csp: str | None = None) -> None:
        self._headers(status, ctype, len(data), csp=csp)
        self.wfile.write(data)

    def _json(self, value) -> None:
        self._send(json.dumps(value).encode(), "application/json")

    def _file(self, path: Path, *, cache: str = "no-store") -> None:
        size = path.stat().st_size
        self._headers(200, _TYPES.get(path.suffix.lower(), "application/octet-stream"), size, cache=cache)
        with open(path, "rb") as f:
            shutil.copyfileobj(f, self.wfile, 1 << 20)

    def _error(self, status: int, reason: str) -> None:
        self._send(json.dumps({"error": reason}).encode(), "application/json", status=status)

    # --- routing ---------------------------------------------------------------------------------
    def do_GET(self) -> None:
        split = urlsplit(self.path)
        path = split.path
        route = path.strip("/").split("/", 1)[0]
        try:
            self._check_request(route)
            self._route(path, parse_qs(split.query))
        except Refused as e:
            self._error(e.status, e.reason)
        except ScannerError as e:
            self._error(404, str(e))
        except (BrokenPipeError, ConnectionResetError):
            pass

    def _route(self, path: str, query: dict) -> None:
        viewer = self.server.viewer
        target = viewer.target
        if path == "/":
            html, csp = _page()
            return self._send(html, "text/html; charset=utf-8", csp=csp)
        if path.startswith("/static/"):
            return self._file(resolve_under(STATIC, path[len("/static/"):]))
        if path.startswith("/vendor/three/"):
            return self._file(resolve_under(VENDOR, path[len("/vendor/three/"):]), cache="max-age=3600")
        if path == "/api/info":
            return self._json({**content.describe(target), "live": viewer.live is not None, "three": THREE_VERSION})
        if path.startswith("/files/"):
            return self._file(resolve_under(target.root, path[len("/files/"):], allowed=target.allowed))
        if path.startswith("/api/thumb/"):
            return self._send(viewer.thumbnail(resolve_under(target.root, path[len("/api/thumb/"):],
                                                             allowed=target.allowed)), "image/png")
        if path.startswith("/api/depth/"):
            return self._send(viewer.depth_picture(resolve_under(target.root, path[len("/api/depth/"):],
                                                                 allowed=target.allowed)), "image/png")
        if path.startswith("/api/error/"):
            rel = path[len("/api/error/"):]
            return self._send(viewer.error_map(resolve_under(target.root, rel, allowed=target.allowed), rel),
                              "application/octet-stream")
        if path.startswith("/live/"):
            return self._live(path[len("/live/"):])
        raise Refused(404, "no such page")

    def _live(self, what: str) -> None:
        live = self.server.viewer.live
        if live is None:
            raise Refused(404, "nothing is running: this viewer shows a finished result")
        if what == "events":
            return self._events(live)
        if what == "state":
            return self._json(live.snapshot())
        if what in ("frame.png", "decoded_map.png"):
            data = live.image_png(what[:-4])
            if data is None:
                raise Refused(404, "not yet")
            return self._send(data, "image/png")
        if what == "points.bin":
            return self._send(live.points_bytes(), "application/octet-stream")
        raise Refused(404, "no such live resource")

    def _events(self, live: LiveFeed) -> None:
        self._headers(200, "text/event-stream")
        self.wfile.write(b"retry: 2000\n\n")
        snapshot, last_sent, quiet_s = live.snapshot(), 0.0, 0.0
        stop = self.server.viewer.stopping
        while not stop.is_set():
            if snapshot is not None:
                wait = live.min_interval_s - (time.monotonic() - last_sent)
                if wait > 0:
                    time.sleep(wait)
                    snapshot = live.snapshot()          # the newest, after the pause
                self.wfile.write(b"data: " + json.dumps(snapshot).encode() + b"\n\n")
                self.wfile.flush()
                last_sent, quiet_s = time.monotonic(), 0.0
                seq = snapshot["seq"]
            snapshot = live.wait(seq, 1.0)
            if snapshot is None:
                quiet_s += 1.0
                if quiet_s >= 15.0:                     # a comment keeps proxies and the browser patient
                    self.wfile.write(b": keep-alive\n\n")
                    self.wfile.flush()
                    quiet_s = 0.0


class ViewerServer:
    """The viewer on ``http://127.0.0.1:PORT/`` for ``target``; with ``live``, also a running job's progress.

    Use as a context manager, or :meth:`start` and :meth:`stop`. ``port=0`` takes a free port.
    """

    def __init__(self, target: content.Target, *, port: int = 0, live: LiveFeed | None = None) -> None:
        require_three()
        self.target = target
        self.live = live
        self.stopping = threading.Event()
        self._cache: dict[tuple, bytes] = {}
        self._cache_lock = threading.Lock()
        try:
            self._httpd = _Server(self, port)
        except OSError as e:
            raise ScannerError(f"cannot listen on {HOST}:{port} ({e.strerror}); choose another --port, or 0 for "
                               f"a free one") from None
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        return self._httpd.server_address[1]

    @property
    def url(self) -> str:
        return f"http://{HOST}:{self.port}/"

    def start(self) -> ViewerServer:
        self._thread = threading.Thread(target=self._httpd.serve_forever, name="scanner-viewer", daemon=True)
        self._thread.start()
        log.info("viewer on %s serving %s", self.url, self.target.root)
        return self

    def stop(self) -> None:
        self.stopping.set()
        if self._thread is not None:
            self._httpd.shutdown()
            self._thread.join(timeout=5)
        self._httpd.server_close()

    def __enter__(self) -> Self:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # --- pictures and maps made on request (cached by file and modification time) -------------
    def _cached(self, key: tuple, make) -> bytes:
        with self._cache_lock:
            if key in self._cache:
                return self._cache[key]
        data = make()
        with self._cache_lock:
            if len(self._cache) > 256:
                self._cache.clear()
            self._cache[key] = data
        return data

    def thumbnail(self, path: Path) -> bytes:
        """A camera frame (PNG or JPEG) shrunk to :data:`THUMB_WIDTH` pixels."""
        if path.suffix.lower() not in (".png", ".jpg", ".jpeg", ".tif", ".tiff"):
            raise Refused(404, "not an image")

        def make() -> bytes:
            from scanner.io.images import read_8bit
            image = read_8bit(path)
            h, w = image.shape[:2]
            if w > THUMB_WIDTH:
                image = cv2.resize(image, (THUMB_WIDTH, round(h * THUMB_WIDTH / w)), interpolation=cv2.INTER_AREA)
            return _png(image)
        return self._cached(("thumb", str(path), path.stat().st_mtime_ns), make)

    def depth_picture(self, path: Path) -> bytes:
        """A range scan's depth, colour-mapped (turbo), black where it has no points."""
        if path.suffix.lower() != ".npz":
            raise Refused(404, "not a range scan")

        def make() -> bytes:
            from scanner.geometry.range_scan import RangeScan
            from scanner.io.previews import colour_map
            scan = RangeScan.load(path)
            return _png(colour_map(scan.depth, scan.valid))
        return self._cached(("depth", str(path), path.stat().st_mtime_ns), make)

    def error_map(self, path: Path, rel: str) -> bytes:
        """Each vertex's distance (metres, float32 little-endian) from the PLY ``path`` to the ground truth."""
        truth = content.truth_for(self.target, rel)
        if truth is None or path.suffix.lower() != ".ply":
            raise Refused(404, "no ground truth to compare this mesh with")

        def make() -> bytes:
            from scanner.demo.evaluation import distances_to_mesh
            from scanner.io.ply import read_ply
            mesh, gt = read_ply(path), read_ply(truth)
            return distances_to_mesh(mesh.vertices, gt.vertices, gt.triangles).astype("<f4").tobytes()
        return self._cached(("error", str(path), path.stat().st_mtime_ns, str(truth), truth.stat().st_mtime_ns),
                            make)


def _png(image: np.ndarray) -> bytes:
    bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image
    ok, buf = cv2.imencode(".png", bgr)
    if not ok:
        raise ScannerError("could not encode a preview as PNG")
    return buf.tobytes()
