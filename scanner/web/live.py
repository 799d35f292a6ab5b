"""The live feed: a progress sink (:mod:`scanner.progress.events`) that the web server serves to pages.

While ``scanner scan --view`` or ``scanner demo --view`` runs, :class:`LiveFeed` keeps what a page
shows: the tasks running (stage, label, count, station), the last ones finished, the notes, and the
latest artifacts: the last camera frame, the last decoded map, the points of the range scans so far
(thinned, in the turntable frame: the growing model) and the last mesh written. Every change bumps
``seq``; the server's server-sent-events stream (:meth:`LiveFeed.wait`) sends a snapshot whenever it
moves (at most ``max_rate_hz`` a second), and the page fetches an artifact only when its version
changed. Images are kept as arrays and encoded to PNG when a page asks, in the server's thread.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from pathlib import Path

import cv2
import numpy as np

from scanner.progress.events import ArtifactEvent, Event, NoteEvent, TaskEvent

#: The growing model keeps at most this many points (older views are thinned further).
MAX_POINTS = 300_000
#: Frames and decoded maps are shrunk to at most this width for the page.
MAX_IMAGE_WIDTH = 640


class LiveFeed:
    """What the page shows of a run in progress (thread-safe: written by the run, read by the server)."""

    def __init__(self, root: Path, *, max_rate_hz: float = 5.0) -> None:
        self.root = Path(root).resolve()
        self.min_interval_s = 1.0 / max_rate_hz
        self._cond = threading.Condition()
        self.seq = 0
        self._tasks: dict[int, dict] = {}
        self._finished_tasks: deque[dict] = deque(maxlen=40)
        self._notes: deque[str] = deque(maxlen=50)
        self._versions: dict[str, int] = {}
        self._info: dict[str, dict] = {}
        self._images: dict[str, np.ndarray] = {}
        self._png: dict[str, tuple[int, bytes]] = {}
        self._points: list[np.ndarray] = []
        self._mesh: str | None = None
        self.finished = False
        self.outcome: str | None = None
        self.started = time.time()

    # --- the sink --------------------------------------------------------------------------------
    def handle(self, event: Event) -> None:
        if isinstance(event, ArtifactEvent):
            self._artifact(event)         # made outside the lock: it may read a file
            return
        with self._cond:
            if isinstance(event, TaskEvent):
                record = {"id": event.id, "parent": event.parent, "depth": event.depth, "stage": event.stage,
                          "label": event.label, "done": event.done, "total": event.total, "unit": event.unit,
                          "info": {k: _jsonable(v) for k, v in event.info.items()},
                          "elapsed_s": round(event.elapsed_s, 2)}
                if event.kind == "end":
                    self._tasks.pop(event.id, None)
                    self._finished_tasks.append({**record, "failed": event.failed})
                else:
                    self._tasks[event.id] = record
                    if event.kind == "start" and event.stage == "range_scans":
                        self._points.clear()        # a new reconstruction grows its own model
                        self._bump("points")
            elif isinstance(event, NoteEvent):
                self._notes.append(event.message)
            self._changed()

    def _artifact(self, event: ArtifactEvent) -> None:
        if event.name not in ("frame", "decoded_map", "points", "mesh"):
            return
        value = event.value()
        with self._cond:
            if event.name in ("frame", "decoded_map"):
                self._images[event.name] = _shrink(np.asarray(value))
            elif event.name == "points":
                self._add_points(np.asarray(value, dtype=np.float32).reshape(-1, 3))
            else:
                path = Path(value).resolve()
                if not path.is_relative_to(self.root):
                    return                  # only what the page may fetch
                self._mesh = path.relative_to(self.root).as_posix()
            self._info[event.name] = {k: _jsonable(v) for k, v in event.info.items()}
            self._bump(event.name)
            self._changed()

    def _add_points(self, points: np.ndarray) -> None:
        self._points.append(points)
        while sum(len(p) for p in self._points) > MAX_POINTS:
            self._points = [p[::2] for p in self._points]       # thin every view alike

    def _bump(self, name: str) -> None:
        self._versions[name] = self._versions.get(name, 0) + 1

    def _changed(self) -> None:
        self.seq += 1
        self._cond.notify_all()

    def finish(self, outcome: str = "finished") -> None:
        """The run ended (``outcome``: "finished", or what went wrong)."""
        with self._cond:
            self.finished = True
            self.outcome = outcome
            self._changed()

    # --- what the server reads -------------------------------------------------------------------
    def snapshot(self) -> dict:
        with self._cond:
            return self._snapshot()

    def _snapshot(self) -> dict:
        artifacts = {name: {"version": v, "info": self._info.get(name, {})} for name, v in self._versions.items()}
        if "points" in artifacts:
            artifacts["points"]["count"] = int(sum(len(p) for p in self._points))
        if self._mesh is not None:
            artifacts["mesh"]["path"] = self._mesh
        return {"seq": self.seq, "tasks": sorted(self._tasks.values(), key=lambda t: t["id"]),
                "finished_tasks": list(self._finished_tasks)[-12:], "notes": list(self._notes)[-8:],
                "artifacts": artifacts, "finished": self.finished, "outcome": self.outcome,
                "elapsed_s": round(time.time() - self.started, 1)}

    def wait(self, seq: int, timeout_s: float) -> dict | None:
        """The next snapshot after ``seq`` (None after ``timeout_s`` without a change)."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self.seq == seq:
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            return self._snapshot()

    def image_png(self, name: str) -> bytes | None:
        """The latest ``frame`` or ``decoded_map`` as PNG (encoded once per version)."""
        with self._cond:
            image, version = self._images.get(name), self._versions.get(name, 0)
            cached = self._png.get(name)
        if image is None:
            return None
        if cached is not None and cached[0] == version:
            return cached[1]
        bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR) if image.ndim == 3 else image
        ok, buf = cv2.imencode(".png", bgr)
        data = buf.tobytes() if ok else b""
        with self._cond:
            self._png[name] = (version, data)
        return data

    def points_bytes(self) -> bytes:
        """The growing model's points, float32 x, y, z (metres, turntable frame), little-endian."""
        with self._cond:
            points = list(self._points)
        if not points:
            return b""
        return np.concatenate(points).astype("<f4").tobytes()


def _shrink(image: np.ndarray) -> np.ndarray:
    if image.dtype != np.uint8:
        image = cv2.normalize(image, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    h, w = image.shape[:2]
    if w > MAX_IMAGE_WIDTH:
        image = cv2.resize(image, (MAX_IMAGE_WIDTH, round(h * MAX_IMAGE_WIDTH / w)), interpolation=cv2.INTER_AREA)
    return np.ascontiguousarray(image)


def _jsonable(value):
    if isinstance(value, (np.generic,)):
        return value.item()
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return str(value)
