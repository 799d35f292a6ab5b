"""Driving the viewer in headless Chromium (Debian's package) with Playwright, the network blocked.

The ``browser`` fixture (module-scoped) is in this folder's ``conftest.py``; :class:`Page` opens the
viewer, aborts and records every request that is not for the viewer's own server, and reads the page.
"""

from __future__ import annotations

import shutil

import cv2
import numpy as np

CHROMIUM = shutil.which("chromium")
#: What Chromium needs here: no sandbox (root), software GL, and none of its own network traffic.
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync"]
BACKGROUND = np.array([0x1d, 0x20, 0x23])       # the page's background (RGB)
OVERLAYS = ["scalebar", "units-note", "legend", "readout", "hint", "status"]


class Page:
    """A page of the viewer with every request that does not go to it blocked and recorded."""

    def __init__(self, context, url: str) -> None:
        self.origin = url.rstrip("/") + "/"
        self.page = context.new_page()
        self.outside: list[str] = []
        self.errors: list[str] = []
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.route("**/*", self._route)
        self.page.goto(url)

    def _route(self, route) -> None:
        if route.request.url.startswith((self.origin, "data:")):
            route.continue_()
        else:
            self.outside.append(route.request.url)
            route.abort()

    def js(self, expression: str, arg=None):
        return self.page.evaluate(expression, arg)

    def wait_for(self, expression: str, timeout_s: float = 120.0):
        # Generous: software WebGL in a headless Chromium on 2 busy cores took over 30 s to show a
        # 1280-px demo's mesh when the suite ran beside other work; a wait only passes once it holds.
        return self.page.wait_for_function(expression, timeout=timeout_s * 1000)

    def wait_for_mesh(self) -> None:
        self.wait_for("() => document.body.dataset.mesh !== undefined")
        self.js("() => window.scannerViewer.ready")

    def screenshot(self) -> np.ndarray:
        png = self.page.screenshot()
        return cv2.cvtColor(cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)

    def rect(self, selector: str) -> dict:
        return self.js("(s) => { const r = document.querySelector(s).getBoundingClientRect(); "
                       "return {x: r.left, y: r.top, w: r.width, h: r.height}; }", selector)

    def close(self) -> None:
        self.page.close()


def _projected_box(page: Page, lo, hi) -> tuple[float, float, float, float]:
    corners = [[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]
    pts = [page.js("(p) => window.scannerViewer.toScreen(p)", c) for c in corners]
    xs, ys = [p["x"] for p in pts], [p["y"] for p in pts]
    return min(xs), min(ys), max(xs), max(ys)


def _object_pixels(image: np.ndarray) -> np.ndarray:
    return np.abs(image.astype(int) - BACKGROUND).max(axis=2) > 24




def drawn_where_expected(page: Page, lo, hi) -> tuple[float, float]:
    """From a screenshot: the fraction of object pixels inside the projection of the box ``lo``-``hi``
    (metres, scene frame), and outside it (grown by 3 px; HTML overlays left out)."""
    image = page.screenshot()
    canvas = page.rect("#view")
    x0, y0, x1, y1 = _projected_box(page, lo, hi)
    obj = _object_pixels(image)
    inside = np.zeros_like(obj)
    inside[int(y0) + 1:int(y1), int(x0) + 1:int(x1)] = True
    in_canvas = np.zeros_like(obj)
    in_canvas[int(canvas["y"]):int(canvas["y"] + canvas["h"]), int(canvas["x"]):int(canvas["x"] + canvas["w"])] = True
    grown = cv2.dilate(inside.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    for name in OVERLAYS:                   # HTML drawn over the canvas is not the mesh
        r = page.rect(f"#{name}")
        in_canvas[max(int(r["y"]) - 2, 0):int(r["y"] + r["h"]) + 2, max(int(r["x"]) - 2, 0):int(r["x"] + r["w"]) + 2] = False
    assert (x1 - x0) > 0.2 * canvas["w"] or (y1 - y0) > 0.3 * canvas["h"], "the model is drawn too small to judge"
    return float(obj[inside & in_canvas].mean()), float(obj[in_canvas & ~grown].mean())
