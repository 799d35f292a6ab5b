"""Bad input files for the property tests of every reader and the CLI's corpus of bad files.

Every strategy starts from a valid file written by the project's own writer and damages it the
ways files a user hands in are damaged: cut short, bytes changed or inserted, a number in a
header made huge (a count that would allocate gigabytes if believed), a value made NaN, inf,
negative or not a number at all, a JSON value replaced by one of another type or shape, a key
removed. :func:`check_reader` runs a reader on the result: it must either succeed (a mutation
may leave a valid file, e.g. a changed comment) or raise :class:`calibration.errors.ScannerError`
whose message names the file, on one line; any other exception (a warning included: the command
line would print it as a second line) fails the test, as does a reader that allocates far more
memory than the file could describe.
"""

from __future__ import annotations

import json
import re
import tracemalloc
import warnings
from pathlib import Path

from hypothesis import strategies as st

from calibration.errors import ScannerError

#: Replacements for a number in a text file: out of range, non-finite, of another type, huge.
BAD_NUMBERS = ["nan", "NaN", "inf", "-inf", "1e308", "-1", "0", "-0", "4294967296", "99999999999999999999",
               "abc", "", "1.5", "0x10", "1e-320", "[1,2]", "\"text\"", "true", "null"]
#: Replacements for a JSON value: another type, another shape, non-finite, huge, empty.
BAD_JSON_VALUES = [None, True, 0, -1, 1.5, 1e308, float("nan"), float("inf"), float("-inf"), 2**64, "", "text",
                   [], [1], [1, 2], [[1, 2], [3]], [[float("nan")] * 3] * 3, {}, {"a": 1}, [None]]

_NUMBER = re.compile(rb"(?<![A-Za-z_])-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")

#: Bytes a reader may allocate beyond what its file can describe (a fixed allowance for the
#: interpreter and library buffers); a header that declares 10^9 elements must not be believed.
ALLOCATION_ALLOWANCE_BYTES = 64 * 2**20


@st.composite
def byte_mutation(draw, data: bytes) -> bytes:
    """``data`` damaged at the byte level: truncated, bytes replaced, inserted or deleted."""
    kind = draw(st.sampled_from(["truncate", "replace", "insert", "delete", "empty", "duplicate"]))
    n = len(data)
    if kind == "empty" or n == 0:
        return b""
    if kind == "truncate":
        return data[:draw(st.integers(0, n - 1))]
    at = draw(st.integers(0, n - 1))
    if kind == "replace":
        chunk = draw(st.binary(min_size=1, max_size=8))
        return data[:at] + chunk + data[at + len(chunk):]
    if kind == "insert":
        return data[:at] + draw(st.binary(min_size=1, max_size=16)) + data[at:]
    if kind == "duplicate":
        end = draw(st.integers(at, min(n, at + 64)))
        return data[:end] + data[at:end] + data[end:]
    return data[:at] + data[at + draw(st.integers(1, 32)):]


@st.composite
def number_mutation(draw, data: bytes, *, limit: int | None = None) -> bytes:
    """``data`` with one number (among the first ``limit`` bytes, e.g. a header) replaced by a bad one."""
    region = data if limit is None else data[:limit]
    numbers = list(_NUMBER.finditer(region))
    if not numbers:
        return data
    m = draw(st.sampled_from(numbers))
    bad = draw(st.sampled_from(BAD_NUMBERS)).encode()
    return data[:m.start()] + bad + data[m.end():]


@st.composite
def line_mutation(draw, data: bytes) -> bytes:
    """``data`` (text) with a line deleted, duplicated, swapped with another or cut in half."""
    lines = data.split(b"\n")
    i = draw(st.integers(0, len(lines) - 1))
    kind = draw(st.sampled_from(["delete", "duplicate", "swap", "halve"]))
    if kind == "delete":
        del lines[i]
    elif kind == "duplicate":
        lines.insert(i, lines[i])
    elif kind == "swap":
        j = draw(st.integers(0, len(lines) - 1))
        lines[i], lines[j] = lines[j], lines[i]
    else:
        lines[i] = lines[i][:len(lines[i]) // 2]
    return b"\n".join(lines)


def text_mutation(data: bytes, *, header_limit: int | None = None) -> st.SearchStrategy[bytes]:
    """Any of the byte, number and line mutations of a text (or text-headed) file."""
    return st.one_of(byte_mutation(data), number_mutation(data), number_mutation(data, limit=header_limit),
                     line_mutation(data))


def _paths(value, prefix=()):
    yield prefix
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(value, list):
        for i, v in enumerate(value[:4]):
            yield from _paths(v, (*prefix, i))


@st.composite
def json_mutation(draw, document) -> bytes:
    """``document`` (parsed JSON) with one value replaced by one of another type, or a key removed; as bytes.

    NaN and inf are written as JSON's common extension (``NaN``, ``Infinity``), which Python's
    ``json`` reads: a file holding them must be refused where a number must be finite.
    """
    doc = json.loads(json.dumps(document))
    paths = [p for p in _paths(doc) if p]
    if not paths:
        return json.dumps(draw(st.sampled_from(BAD_JSON_VALUES))).encode()
    path = draw(st.sampled_from(paths))
    parent = doc
    for key in path[:-1]:
        parent = parent[key]
    if isinstance(parent, dict) and draw(st.booleans()) and draw(st.booleans()):
        del parent[path[-1]]
    else:
        parent[path[-1]] = draw(st.sampled_from(BAD_JSON_VALUES))
    return json.dumps(doc).encode()


def bad_json(document) -> st.SearchStrategy[bytes]:
    """Structured JSON mutations of ``document`` and byte-level damage to its text."""
    text = json.dumps(document, indent=1).encode()
    return st.one_of(json_mutation(document), json_mutation(document), byte_mutation(text))


#: A small simulated session's rig (2 views, Gray code columns only, a 48-pixel camera): damaged copies of
#: its session are what the session tests and the command line's corpus open.
SMALL_SESSION_RIG = """
[camera]
backend = "sim"
[projector]
backend = "sim"
[turntable]
backend = "sim"
[scan]
views = 2
[scan.options]
rows = false
[sim]
camera_width = 48
seed = 3
"""


def capture_small_session(folder: Path) -> Path:
    """Capture :data:`SMALL_SESSION_RIG` into ``folder / "S"`` (a few seconds); returns the session."""
    from scanner.sessions.start import start_scan

    folder.mkdir(parents=True, exist_ok=True)
    (folder / "rig.toml").write_text(SMALL_SESSION_RIG)
    start_scan(folder / "rig.toml", folder / "S", progress=False)
    return folder / "S"


def check_reader(read, path: Path, *, name_in_message: str | None = None, check_result=None):
    """Run ``read(path)``: a result (checked by ``check_result``) or a one-line ScannerError naming the file.

    Returns the result, or the ScannerError raised. Any other exception propagates (the property
    fails); so does an allocation far beyond what the file's size could describe.
    """
    size = path.stat().st_size if path.exists() else 0
    tracemalloc.start()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")       # a warning would be a second line on the command line's stderr
            result = read(path)
    except ScannerError as e:
        result = e
    finally:
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    limit = ALLOCATION_ALLOWANCE_BYTES + 64 * size
    assert peak < limit, f"reading a {size}-byte file allocated {peak / 2**20:.0f} MiB"
    if isinstance(result, ScannerError):
        message = str(result)
        assert (name_in_message or path.name) in message, f"the message does not name the file: {message!r}"
        assert "\n" not in message, f"the message is not one line: {message!r}"
    elif check_result is not None:
        check_result(result)
    return result
