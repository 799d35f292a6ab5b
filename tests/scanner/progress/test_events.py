"""The progress interface: tasks nest, quiet calls stay quiet, artifacts are made only when watched."""

import io
import logging
import types

import numpy as np
import pytest

from scanner.progress.events import (
    ArtifactEvent,
    NoteEvent,
    TaskEvent,
    artifact,
    iterate,
    note,
    subscribed,
    task,
    watched,
)
from scanner.progress.terminal import BarSafeStream, TerminalProgress, shown


def _recorder():
    events = []
    return events, types.SimpleNamespace(handle=events.append)


def test_tasks_nest_and_report_their_counts():
    events, sink = _recorder()
    with subscribed(sink), task("demo", "the demo") as outer:
        for _ in iterate([1, 2, 3], "capture", "capture (gray)", unit="station"):
            pass
        outer.update(step="evaluation")
        note("reconstructing again with the true calibration")
    tasks = [e for e in events if isinstance(e, TaskEvent)]
    start = [e for e in tasks if e.kind == "start"]
    assert [e.stage for e in start] == ["demo", "capture"]
    inner_end = next(e for e in tasks if e.kind == "end" and e.stage == "capture")
    assert inner_end.parent == start[0].id and inner_end.depth == 1
    assert (inner_end.done, inner_end.total, inner_end.failed) == (3, 3, False)
    assert [e.done for e in tasks if e.stage == "capture" and e.kind == "update"] == [1, 2, 3]
    notes = [e for e in events if isinstance(e, NoteEvent)]
    assert notes[0].task == start[0].id
    assert not watched()


def test_a_failed_task_says_so_and_the_parent_is_restored():
    events, sink = _recorder()
    with subscribed(sink):
        with pytest.raises(RuntimeError), task("fusion", "fusing"):
            raise RuntimeError("boom")
        with task("meshing", "meshing"):
            pass
    ends = [e for e in events if isinstance(e, TaskEvent) and e.kind == "end"]
    assert ends[0].failed and not ends[1].failed
    assert ends[1].parent is None and ends[1].depth == 0


def test_a_quiet_call_silences_everything_inside_it():
    events, sink = _recorder()
    with subscribed(sink):
        with task("reconstruct", "reconstruct", enabled=False):
            with task("range_scans", "range scans") as t:
                t.advance()
            note("hidden")
            artifact("frame", lambda: np.zeros((2, 2), np.uint8))
        with task("after", "after"):
            pass
    assert [e.stage for e in events if isinstance(e, TaskEvent) and e.kind == "start"] == ["after"]
    assert not [e for e in events if isinstance(e, (NoteEvent, ArtifactEvent))]


def test_artifacts_are_made_once_and_only_when_watched():
    made = []

    def make():
        made.append(1)
        return np.ones((4, 4), np.uint8)

    artifact("frame", make)                 # nobody watches: never made
    assert made == []
    seen = []
    sinks = [types.SimpleNamespace(handle=lambda e: seen.append(e.value())) for _ in range(2)]
    with subscribed(sinks[0]), subscribed(sinks[1]):
        artifact("frame", make, station=3)
    assert made == [1] and len(seen) == 2 and seen[0] is seen[1]


def test_a_failing_display_never_stops_the_work(caplog):
    def broken(event):
        raise ValueError("display broke")

    with subscribed(types.SimpleNamespace(handle=broken)), caplog.at_level(logging.WARNING), \
            task("capture", "capture") as t:
        t.advance()
    assert "progress display SimpleNamespace failed" in caplog.text and "display broke" in caplog.text


def test_terminal_lines_without_a_terminal():
    out = io.StringIO()
    with shown(stream=out):
        with task("calibration_capture", "calibration session: board views", total=2, unit="view") as t:
            t.advance()
            t.advance()
        note("a note for people")
    text = out.getvalue()
    assert "calibration session: board views ..." in text
    assert "calibration session: board views: 2/2 views, done in" in text
    assert "a note for people" in text


def test_terminal_bars_and_log_lines_above_them():
    out = io.StringIO()
    sink = TerminalProgress(out, bars=True)
    handler = logging.StreamHandler(BarSafeStream(out))
    log = logging.getLogger("tests.progress.bars")
    log.addHandler(handler)
    log.propagate = False
    try:
        with subscribed(sink), task("fusion", "fusing the views (TSDF)", total=3, unit="view") as t:
            t.advance()
            log.warning("a warning while a bar is drawn")
            t.advance(2)
        sink.close()
    finally:
        log.removeHandler(handler)
    text = out.getvalue()
    assert "fusing the views (TSDF)" in text and "3/3" in text
    # The log line is whole on a line of its own: it did not break into the bar.
    assert any(line.strip() == "a warning while a bar is drawn" for line in text.replace("\r", "\n").split("\n"))
