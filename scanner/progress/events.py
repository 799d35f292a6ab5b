"""One small interface for progress: stages report, sinks subscribe, neither knows the other.

A stage reports through three calls:

* :func:`task` — a piece of work with a count (``with task("capture", "capture (gray)", total=16,
  unit="station") as t: ... t.advance(station=3, angle_deg=67.5)``); tasks opened inside another
  task are its children (per thread, through a context variable), so "range scans" inside "the twin
  reconstruction with the true calibration" says whose it is;
* :func:`note` — one line for people ("reconstructing again with the true calibration");
* :func:`artifact` — a product worth showing while the work goes on: the latest camera frame, a
  decoded map, a view's points, a mesh file. Its value is made lazily, only if a sink asks
  (:meth:`ArtifactEvent.value`), so reporting costs nothing when nobody watches.

Sinks (anything with ``handle(event)``) are subscribed for the duration of a ``with``
block (:func:`subscribed`). Nothing is shown when none is: a library call is quiet. The
command line subscribes the terminal's bars (:mod:`scanner.progress.terminal`) and, with
``--view``, the web page's live feed (:mod:`scanner.web.live`); the stages import neither.
A sink that raises is logged and dropped from that event, never allowed to stop a scan.

Events are delivered synchronously in the reporting thread; sinks that serve other threads
(the web server) copy what they need under their own lock.
"""

from __future__ import annotations

import contextlib
import contextvars
import itertools
import logging
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, Self, TypeVar

log = logging.getLogger(__name__)
T = TypeVar("T")


@dataclass(frozen=True)
class TaskEvent:
    """A task started (``kind="start"``), moved on (``"update"``) or ended (``"end"``).

    Attributes
    ----------
    kind : {"start", "update", "end"}
    id : int
        Unique in the process.
    parent : int or None
        The task this one runs inside.
    depth : int
        0 for a top-level task.
    stage : str
        What kind of work, for programs (``"capture"``, ``"range_scans"``, ``"fusion"``, ...).
    label : str
        What it is, for people.
    done, total : int, int or None
        Units done and expected (None: not known in advance).
    unit : str
    info : mapping
        The latest details (e.g. ``station``, ``angle_deg``, ``step``).
    elapsed_s : float
        Since the task started.
    failed : bool
        On ``"end"``: the task ended by an exception.
    """

    kind: str
    id: int
    parent: int | None
    depth: int
    stage: str
    label: str
    done: int
    total: int | None
    unit: str
    info: Mapping[str, Any]
    elapsed_s: float
    failed: bool = False


@dataclass(frozen=True)
class NoteEvent:
    """A line for people, inside task ``task`` (or none)."""

    message: str
    task: int | None = None


@dataclass(frozen=True)
class ArtifactEvent:
    """A product worth showing now.

    Attributes
    ----------
    name : str
        ``"frame"`` (a camera image, (H, W) or (H, W, 3) uint8), ``"decoded_map"`` (an RGB
        preview image), ``"points"`` ((N, 3) float32, turntable frame, metres) or ``"mesh"``
        (the :class:`pathlib.Path` of a mesh file just written).
    task : int or None
    info : mapping
        What it belongs to (e.g. ``station``, ``label``).
    """

    name: str
    task: int | None
    info: Mapping[str, Any]
    _make: Callable[[], Any] = field(repr=False)
    _cache: list = field(default_factory=list, repr=False, compare=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False, compare=False)

    def value(self) -> Any:
        """The artifact itself, made on the first call (shared by every sink)."""
        with self._lock:
            if not self._cache:
                self._cache.append(self._make())
            return self._cache[0]


Event = TaskEvent | NoteEvent | ArtifactEvent


class ProgressSink(Protocol):
    """Whatever shows progress: the terminal's bars, the web page's live feed, a test's list."""

    def handle(self, event: Event) -> None:
        """Take one event (called in the reporting thread; keep it quick)."""


_sinks: list[ProgressSink] = []
_sinks_lock = threading.Lock()
_ids = itertools.count(1)
_current: contextvars.ContextVar[Task | None] = contextvars.ContextVar("scanner_progress_task", default=None)
#: Inside a task made with ``enabled=False``: everything reported within it is quiet too.
_quiet: contextvars.ContextVar[bool] = contextvars.ContextVar("scanner_progress_quiet", default=False)


def _emit(event: Event) -> None:
    with _sinks_lock:
        sinks = list(_sinks)
    for sink in sinks:
        try:
            sink.handle(event)
        except Exception:
            log.warning("progress display %s failed on %s", type(sink).__name__, type(event).__name__,
                        exc_info=True)


def watched() -> bool:
    """Whether any sink is subscribed (to skip work that only a display needs)."""
    with _sinks_lock:
        return bool(_sinks)


@contextlib.contextmanager
def subscribed(sink: ProgressSink) -> Iterator[ProgressSink]:
    """Deliver every event to ``sink`` inside the ``with`` block."""
    with _sinks_lock:
        _sinks.append(sink)
    try:
        yield sink
    finally:
        with _sinks_lock:
            if sink in _sinks:
                _sinks.remove(sink)


class Task:
    """A running task; use :func:`task` to make one."""

    def __init__(self, stage: str, label: str, total: int | None, unit: str, info: Mapping[str, Any]) -> None:
        self.parent = _current.get()
        self.id = next(_ids)
        self.depth = 0 if self.parent is None else self.parent.depth + 1
        self.stage, self.label, self.total, self.unit = stage, label, total, unit
        self.done = 0
        self.info: dict[str, Any] = dict(info)
        self._t0 = time.perf_counter()

    def _event(self, kind: str, failed: bool = False) -> TaskEvent:
        return TaskEvent(kind, self.id, None if self.parent is None else self.parent.id, self.depth, self.stage,
                         self.label, self.done, self.total, self.unit, dict(self.info),
                         time.perf_counter() - self._t0, failed)

    def advance(self, n: int = 1, **info: Any) -> None:
        """``n`` more units done; ``info`` updates the details."""
        self.done += n
        self.info.update(info)
        if _sinks:                      # nobody watching: no event to build
            _emit(self._event("update"))

    def update(self, **info: Any) -> None:
        """New details without progress (e.g. the station now being captured)."""
        self.info.update(info)
        if _sinks:
            _emit(self._event("update"))

    def set_total(self, total: int | None) -> None:
        self.total = total
        if _sinks:
            _emit(self._event("update"))

    def note(self, message: str) -> None:
        _emit(NoteEvent(message, self.id))

    def __enter__(self) -> Self:
        _current.set(self)
        _emit(self._event("start"))
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        # Restore the parent explicitly (not by token): a generator closed late must not fail here.
        _current.set(self.parent)
        _emit(self._event("end", failed=exc_type is not None))


class _Quiet:
    """The task of a call made with ``progress=False``: reports nothing, and nor does what runs inside it."""

    id = None
    done = 0

    def __init__(self) -> None:
        self._was_quiet = False

    def advance(self, n: int = 1, **info: Any) -> None:
        pass

    def update(self, **info: Any) -> None:
        pass

    def set_total(self, total: int | None) -> None:
        pass

    def note(self, message: str) -> None:
        pass

    def __enter__(self) -> Self:
        self._was_quiet = _quiet.get()
        _quiet.set(True)
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        _quiet.set(self._was_quiet)


def task(stage: str, label: str, *, total: int | None = None, unit: str = "", enabled: bool = True,
         **info: Any) -> Task | _Quiet:
    """A context manager for one piece of work; ``enabled=False`` gives one that reports nothing (and
    silences what is reported inside it)."""
    return Task(stage, label, total, unit, info) if enabled and not _quiet.get() else _Quiet()


def iterate(items: Iterable[T], stage: str, label: str, *, total: int | None = None, unit: str = "",
            enabled: bool = True) -> Iterator[T]:
    """``items``, one :meth:`Task.advance` after each (total from ``len(items)`` when it has one)."""
    if total is None and hasattr(items, "__len__"):
        total = len(items)      # type: ignore[arg-type]
    with task(stage, label, total=total, unit=unit, enabled=enabled) as t:
        for item in items:
            yield item
            t.advance()


def note(message: str, *, enabled: bool = True) -> None:
    """One line for people, inside the current task."""
    if enabled and not _quiet.get():
        current = _current.get()
        _emit(NoteEvent(message, None if current is None else current.id))


def artifact(name: str, make: Callable[[], Any], *, enabled: bool = True, **info: Any) -> None:
    """Offer a product to the sinks; ``make()`` is called only if one of them wants it."""
    if enabled and not _quiet.get() and watched():
        current = _current.get()
        _emit(ArtifactEvent(name, None if current is None else current.id, info, make))
