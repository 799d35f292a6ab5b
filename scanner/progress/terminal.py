"""The terminal's progress: a tqdm bar per task, or plain lines where the output is not a terminal.

:class:`TerminalProgress` is a sink of :mod:`scanner.progress.events`. On a terminal every task
gets a bar, indented by its depth (a child's bar goes when it ends, a top-level one stays);
notes and log lines are written above the bars (:class:`BarSafeStream`), so neither a warning
nor a log record breaks into a bar. Where the output is a file or a pipe (CI, ``2> log``),
it writes a line when a top-level or second-level task starts, one at most every
``line_interval_s`` while it runs, and one when it ends, instead of redrawing bars.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Iterator
from typing import TextIO

from tqdm import tqdm

from scanner.progress.events import ArtifactEvent, Event, NoteEvent, TaskEvent, subscribed


class BarSafeStream:
    """A text stream that writes through :func:`tqdm.write`, above any progress bar on screen.

    Give it to a :class:`logging.StreamHandler` so log lines and captured warnings do not
    break into the bars.
    """

    def __init__(self, stream: TextIO | None = None) -> None:
        self._stream = stream

    @property
    def stream(self) -> TextIO:
        return self._stream if self._stream is not None else sys.stderr

    def write(self, text: str) -> int:
        if text:
            tqdm.write(text, file=self.stream, end="")
        return len(text)

    def flush(self) -> None:
        self.stream.flush()

    def isatty(self) -> bool:
        return bool(getattr(self.stream, "isatty", lambda: False)())


def _count(done: int, total: int | None, unit: str) -> str:
    units = f" {unit}s" if unit and (total or done) != 1 else f" {unit}" if unit else ""
    return f"{done}/{total}{units}" if total is not None else f"{done}{units}"


class TerminalProgress:
    """Show progress events on a terminal (bars) or in a log (lines).

    Parameters
    ----------
    stream : text stream, optional
        Default: standard error.
    bars : bool, optional
        Draw bars (default: when ``stream`` is a terminal).
    line_interval_s : float
        Without bars: at most one line per task this often while it runs.
    """

    def __init__(self, stream: TextIO | None = None, *, bars: bool | None = None,
                 line_interval_s: float = 10.0) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.bars = bool(getattr(self.stream, "isatty", lambda: False)()) if bars is None else bars
        self.line_interval_s = line_interval_s
        self._bars: dict[int, tqdm] = {}
        self._last_line: dict[int, float] = {}
        self._lock = threading.Lock()

    def handle(self, event: Event) -> None:
        with self._lock:
            if isinstance(event, TaskEvent):
                (self._bar if self.bars else self._line)(event)
            elif isinstance(event, NoteEvent):
                self._write(event.message)
            elif isinstance(event, ArtifactEvent):
                return      # pictures are for the web page

    def close(self) -> None:
        with self._lock:
            for bar in self._bars.values():
                bar.close()
            self._bars.clear()

    # --- output ----------------------------------------------------------------------------------
    def _write(self, text: str) -> None:
        if self.bars:
            tqdm.write(text, file=self.stream)
        else:
            print(text, file=self.stream, flush=True)

    def _bar(self, e: TaskEvent) -> None:
        bar = self._bars.get(e.id)
        if e.kind == "start" and bar is None:
            # A task without a count shows how long it has run (a counter of nothing says nothing).
            fmt = None if e.total is not None else "{desc}: {elapsed}{postfix}"
            self._bars[e.id] = tqdm(total=e.total, desc=e.label, unit=e.unit or "it", file=self.stream,
                                    position=e.depth, leave=e.depth == 0, dynamic_ncols=True, bar_format=fmt)
            return
        if bar is None:
            return
        if bar.total != e.total:
            bar.total = e.total
        if e.done != bar.n:
            bar.update(e.done - bar.n)
        postfix = _postfix(e.info)
        if postfix:
            bar.set_postfix_str(postfix, refresh=False)
        if e.kind == "end":
            bar.refresh()
            bar.close()
            del self._bars[e.id]

    def _line(self, e: TaskEvent) -> None:
        indent = "  " * e.depth
        now = time.monotonic()
        if e.kind == "start":
            self._last_line[e.id] = now
            if e.depth <= 1:
                self._write(f"{indent}{e.label} ...")
        elif e.kind == "update":
            if now - self._last_line.get(e.id, now) >= self.line_interval_s:
                self._last_line[e.id] = now
                detail = _postfix(e.info)
                self._write(f"{indent}{e.label}: {_count(e.done, e.total, e.unit)}"
                            f"{', ' + detail if detail else ''} ({e.elapsed_s:.0f} s)")
        else:
            self._last_line.pop(e.id, None)
            how = "failed after" if e.failed else "done in"
            count = _count(e.done, e.total, e.unit) + ", " if (e.total or e.done) else ""
            self._write(f"{indent}{e.label}: {count}{how} {e.elapsed_s:.1f} s")


def _postfix(info) -> str:
    parts = []
    for k, v in info.items():
        if isinstance(v, float):
            v = f"{v:.1f}"
        parts.append(f"{k}={v}" if k != "step" else str(v))
    return ", ".join(parts)


@contextlib.contextmanager
def shown(enabled: bool = True, *, stream: TextIO | None = None) -> Iterator[TerminalProgress | None]:
    """Show progress on the terminal inside the ``with`` block (nothing if not ``enabled``)."""
    if not enabled:
        yield None
        return
    sink = TerminalProgress(stream)
    with subscribed(sink):
        try:
            yield sink
        finally:
            sink.close()


def bar_safe_input(prompt: str) -> str:
    """:func:`input`, with the progress bars cleared while the person reads the prompt and answers."""
    with tqdm.external_write_mode(file=sys.stderr):
        return input(prompt)
