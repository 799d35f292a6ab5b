"""``scanner view PATH``: a mesh, a scan session or a demo folder in the browser, served from 127.0.0.1.

The page (:mod:`scanner.web`) turns, zooms and pans the mesh, shades it by its normals or its
vertex colours, measures distances in millimetres with a scale bar, shows a session's views on
the turntable and a demo's report with an error colour map against the ground truth. It stays up
until Ctrl-C. ``--view`` on ``scanner scan`` and ``scanner demo`` serves the same page while they run.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
import threading
import webbrowser
from pathlib import Path

from scanner.commands.args import int_at_least

NAME = "view"


def port_number(text: str) -> int:
    value = int_at_least(0)(text)
    if value > 65535:
        raise argparse.ArgumentTypeError(f"a port is at most 65535, got {value}")
    return value


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("view", help="look at a mesh, a scan session or a demo folder in the browser",
                       description="Serve a local web page (on 127.0.0.1 only) showing a mesh (PLY, STL, OBJ, "
                                   "GLB), a scan session or a demo folder: orbit, zoom, pan, normals and colour "
                                   "shading, a distance tool in millimetres and a scale bar; a session's views on "
                                   "the turntable; a demo's report and its error map against the ground truth. "
                                   "Works offline (three.js ships with scanner). Ctrl-C stops it.")
    p.add_argument("path", type=Path, help="mesh file, session folder or demo folder")
    p.add_argument("--port", type=port_number, default=0, metavar="N", help="port on 127.0.0.1 (default: a free one)")
    p.add_argument("--no-browser", action="store_true", help="only print the address; do not open a browser")
    return p


def add_view_options(p: argparse.ArgumentParser) -> None:
    """``--view``, ``--view-port``, ``--no-browser`` of the commands that can be watched while they run."""
    p.add_argument("--view", action="store_true",
                   help="watch it in the browser while it runs (stage, station, latest decoded map, the growing "
                        "model); the page stays up afterwards until Ctrl-C")
    p.add_argument("--view-port", type=port_number, default=0, metavar="N",
                   help="port of --view on 127.0.0.1 (default: a free one)")
    p.add_argument("--no-browser", action="store_true", help="with --view: only print the address")


def _announce(url: str, what: str, *, browser: bool) -> None:
    print(f"{what}: {url}", file=sys.stderr, flush=True)
    if not browser:
        return
    # Without a display, Python's webbrowser falls back to text browsers (lynx, w3m) that would take over
    # this terminal: then only say where the page is.
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print("no display here: open the address above in a browser (on another machine, forward the port: "
              "ssh -L PORT:127.0.0.1:PORT)", file=sys.stderr, flush=True)
        return
    if not webbrowser.open(url):
        print("could not open a browser: open the address above in one", file=sys.stderr, flush=True)


def _wait_for_ctrl_c() -> None:
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        print("viewer stopped", file=sys.stderr)


@contextlib.contextmanager
def live_view(args: argparse.Namespace, folder: Path):
    """With ``--view``: serve ``folder`` and the run's progress while the block runs, then until Ctrl-C."""
    if not getattr(args, "view", False):
        yield None
        return
    from scanner.progress.events import subscribed
    from scanner.web.content import target_for
    from scanner.web.live import LiveFeed
    from scanner.web.server import ViewerServer

    folder.mkdir(parents=True, exist_ok=True)
    feed = LiveFeed(folder)
    with ViewerServer(target_for(folder, live=True), port=args.view_port, live=feed) as server:
        _announce(server.url, "live view", browser=not args.no_browser)
        try:
            with subscribed(feed):
                yield feed
        except BaseException as e:
            feed.finish("interrupted" if isinstance(e, KeyboardInterrupt) else f"failed: {e}")
            raise
        if not feed.finished:
            feed.finish("finished")
        if feed.outcome == "finished":
            print(f"the live view stays at {server.url} with the result; Ctrl-C stops it", file=sys.stderr,
                  flush=True)
            _wait_for_ctrl_c()


def run(args: argparse.Namespace) -> int:
    from scanner.web.content import check_viewable, target_for
    from scanner.web.server import ViewerServer

    target = target_for(args.path)
    check_viewable(target)
    with ViewerServer(target, port=args.port) as server:
        _announce(server.url, f"viewing {args.path}", browser=not args.no_browser)
        _wait_for_ctrl_c()
    return 0
