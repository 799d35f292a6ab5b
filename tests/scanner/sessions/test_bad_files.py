"""Property tests: session folders (``session.json``, ``station.json``, frames) and rig TOML files, damaged.

A small session captured once on the simulated rig is copied for every example, one of its files
damaged (:mod:`tests.bad_files`), and opened the way ``scanner reconstruct`` opens it: the manifest,
every station's record and the first complete station's frames. The rig files are the shipped
examples, with values replaced by ones of another type, out of range, non-finite or huge. Each
must give a usable result or one ScannerError naming the file, never another exception.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("hypothesis")
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from scanner.sessions.folder import Session  # noqa: E402
from scanner.sessions.rig_file import load_rig_file  # noqa: E402
from tests.bad_files import bad_json, byte_mutation, capture_small_session, check_reader, text_mutation  # noqa: E402
from tests.conftest import HYPOTHESIS_EXAMPLES  # noqa: E402
from tests.paths import EXAMPLES as EXAMPLE_DIR  # noqa: E402

#: Opening a session (checksums, decoding its frames) costs ~100 ms: half the profile's examples.
SESSION_EXAMPLES = settings(max_examples=max(5, HYPOTHESIS_EXAMPLES // 2))


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    return capture_small_session(tmp_path_factory.mktemp("bad_sessions"))


def open_session(path: Path):
    """What ``scanner reconstruct`` reads of a session before processing: manifest, records, frames."""
    session = Session(path)
    complete = [s.index for s in session.stations if session.completed_record(s.index) is not None]
    for index in complete[:1]:
        record = session.read_record(index)
        frames = session.load_frames(index, [f.name for f in record.frames])
        assert frames.dtype in (np.uint8, np.uint16) and frames.ndim in (3, 4)
    return session


def _copy(session: Path) -> tuple[tempfile.TemporaryDirectory, Path]:
    """A copy of ``session`` made of hard links (cheap): replace a file with :func:`_write`, never in place."""
    tmp = tempfile.TemporaryDirectory()
    copy = Path(tmp.name) / "S"
    shutil.copytree(session, copy, copy_function=os.link)
    return tmp, copy


def _write(path: Path, data: bytes) -> None:
    path.unlink()                   # a hard link to the original session's file: break it first
    path.write_bytes(data)


@SESSION_EXAMPLES
@given(data=st.data())
def test_a_damaged_manifest_gives_a_session_or_a_clear_error(session, data):
    manifest = json.loads((session / "session.json").read_text())
    damaged = data.draw(bad_json(manifest))
    tmp, copy = _copy(session)
    with tmp:
        _write(copy / "session.json", damaged)
        check_reader(open_session, copy, name_in_message="S")


@SESSION_EXAMPLES
@given(data=st.data())
def test_a_damaged_station_record_gives_a_session_or_a_clear_error(session, data):
    record = json.loads((session / "frames" / "station_000" / "station.json").read_text())
    damaged = data.draw(bad_json(record))
    tmp, copy = _copy(session)
    with tmp:
        _write(copy / "frames" / "station_000" / "station.json", damaged)
        check_reader(open_session, copy, name_in_message="S")


@SESSION_EXAMPLES
@given(data=st.data())
def test_a_damaged_frame_with_a_matching_checksum_is_a_clear_error(session, data):
    """A frame replaced after capture, its checksum updated to match (e.g. by another tool)."""
    station = session / "frames" / "station_000"
    record = json.loads((station / "station.json").read_text())
    frame = data.draw(st.sampled_from(record["frames"]))
    damaged = data.draw(byte_mutation((station / frame["file"]).read_bytes()))
    tmp, copy = _copy(session)
    with tmp:
        _write(copy / "frames" / "station_000" / frame["file"], damaged)
        frame["sha256"] = hashlib.sha256(damaged).hexdigest()
        _write(copy / "frames" / "station_000" / "station.json", json.dumps(record).encode())
        check_reader(open_session, copy, name_in_message="S")


#: TOML values of other types and ranges, for ``key = value`` lines of a rig file.
BAD_TOML_VALUES = ["-1", "0", "nan", "inf", "-inf", "1e308", "99999999999999999999", '"text"', '""', "true",
                   "[]", "[1, 2]", '["a"]', "{}", "{ a = 1 }", "1.5", "1979-05-27", "0x7fffffffffffffff"]
_ASSIGNMENT = re.compile(rb"^(\s*[A-Za-z_][\w-]*\s*=\s*)(.+?)(\s*(#.*)?)$", re.MULTILINE)


@st.composite
def toml_mutation(draw, text: bytes) -> bytes:
    """``text`` with one ``key = value`` given a value of another type or range."""
    lines = list(_ASSIGNMENT.finditer(text))
    m = draw(st.sampled_from(lines))
    bad = draw(st.sampled_from(BAD_TOML_VALUES)).encode()
    return text[:m.start(2)] + bad + text[m.end(2):]


EXAMPLES = sorted(EXAMPLE_DIR.glob("*.toml"))


@pytest.mark.parametrize("example", EXAMPLES, ids=[p.stem for p in EXAMPLES])
@given(data=st.data())
def test_a_damaged_rig_file_gives_a_rig_or_a_clear_error(example, data):
    text = example.read_bytes()
    damaged = data.draw(st.one_of(toml_mutation(text), toml_mutation(text), text_mutation(text)))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / example.name
        path.write_bytes(damaged)
        check_reader(load_rig_file, path)
