"""Reading any PLY file element by element: ASCII or binary, list properties, ``obj_info`` lines.

:mod:`scanner.io.ply` reads triangle meshes; range scanners write PLY files
that hold other elements too (a ``range_grid`` of vertex-index lists, per-vertex
``confidence`` or ``intensity``) and header lines that no PLY library expects:
Cyberware files carry ``obj_info`` lines (``num_cols``, ``num_rows``, ...), and
six of Stanford's dragon scans as distributed have lines that say just
``bye`` between them and ``element vertex``, on which Open3D's RPly stops
("Unexpected token 'bye'"). This reader keeps every element with its
properties, collects ``obj_info`` as a dictionary and skips header lines it
does not know, naming them in the result.

Fixed-size elements are decoded with numpy (a structured dtype for binary
files, one token array for ASCII ones); elements with list properties are
walked entry by entry (a range grid of 10^5 entries takes a few tens of
milliseconds). No library on the package index reads ``obj_info`` and
tolerates unknown header lines (``plyfile`` rejects them), hence this module.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calibration.errors import ScannerError

_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
          "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
          "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}
_FORMATS = {"ascii": None, "binary_little_endian": "<", "binary_big_endian": ">"}


@dataclass(frozen=True)
class PlyProperty:
    """One property of an element: a scalar (``count_type`` None) or a list."""

    name: str
    value_type: str
    count_type: str | None = None

    @property
    def is_list(self) -> bool:
        return self.count_type is not None


@dataclass(eq=False)
class PlyElement:
    """An element's data: scalar properties as (N,) arrays, list properties as lists of arrays (or an
    (N, n) array when every entry of a binary file's list has the same length n)."""

    name: str
    count: int
    properties: list[PlyProperty]
    data: dict[str, np.ndarray | list[np.ndarray]] = field(default_factory=dict)

    def list_data(self, names: tuple[str, ...] = ("vertex_indices", "vertex_index")):
        """The first list property among ``names`` (else the first list property), or None: a list of
        arrays, or an (N, n) array when every entry has n values."""
        lists = [p.name for p in self.properties if p.is_list]
        name = next((n for n in names if n in lists), lists[0] if lists else None)
        return None if name is None else self.data.get(name)


@dataclass(eq=False)
class PlyFile:
    """A parsed PLY file.

    Attributes
    ----------
    format : {"ascii", "binary_little_endian", "binary_big_endian"}
    elements : dict
        Name -> :class:`PlyElement`, in file order.
    comments : list of str
    obj_info : dict
        ``obj_info KEY VALUE`` lines (values as strings; ``obj_info`` lines of one word map to "").
    skipped_header_lines : list of str
        Header lines that are not PLY keywords (e.g. ``bye``), ignored.
    """

    format: str
    elements: dict[str, PlyElement]
    comments: list[str] = field(default_factory=list)
    obj_info: dict[str, str] = field(default_factory=dict)
    skipped_header_lines: list[str] = field(default_factory=list)


def _parse_header(f, path: Path) -> PlyFile:
    if f.readline().strip() != b"ply":
        raise ScannerError(f"{path} is not a PLY file (no 'ply' magic); check the path")
    ply = PlyFile("", {})
    current: PlyElement | None = None
    while True:
        raw = f.readline()
        if not raw:
            raise ScannerError(f"{path}: the PLY header has no end_header; the file is truncated")
        line = raw.decode("ascii", errors="replace").strip()
        words = line.split()
        if not words:
            continue
        key = words[0]
        if key == "format":
            if len(words) < 2 or words[1] not in _FORMATS:
                raise ScannerError(f"{path}: unknown PLY format line {line!r}")
            ply.format = words[1]
        elif key == "comment":
            ply.comments.append(line[len("comment"):].strip())
        elif key == "obj_info":
            ply.obj_info[words[1] if len(words) > 1 else ""] = " ".join(words[2:])
        elif key == "element":
            if len(words) != 3 or not words[2].isdigit():
                raise ScannerError(f"{path}: bad PLY element line {line!r}")
            if words[1] in ply.elements:
                raise ScannerError(f"{path}: the PLY header declares element {words[1]!r} twice")
            current = PlyElement(words[1], int(words[2]), [])
            ply.elements[current.name] = current
        elif key == "property":
            if current is None:
                raise ScannerError(f"{path}: PLY property {line!r} before any element")
            if words[-1] in {p.name for p in current.properties} or words[-1].endswith("__count"):
                raise ScannerError(f"{path}: element {current.name} declares property {words[-1]!r} twice")
            if len(words) == 5 and words[1] == "list" and words[2] in _TYPES and words[3] in _TYPES:
                current.properties.append(PlyProperty(words[4], words[3], words[2]))
            elif len(words) == 3 and words[1] in _TYPES:
                current.properties.append(PlyProperty(words[2], words[1]))
            else:
                raise ScannerError(f"{path}: bad PLY property line {line!r}")
        elif key == "end_header":
            if not ply.format:
                raise ScannerError(f"{path}: the PLY header has no format line")
            return ply
        else:
            ply.skipped_header_lines.append(line)


def _read_ascii(body: bytes, ply: PlyFile, path: Path) -> None:
    # Every entry is one line of at least one token (an empty list is "0"): blank lines are not entries.
    lines = [ln for ln in body.split(b"\n") if ln.strip()]
    pos = 0
    for el in ply.elements.values():
        rows = lines[pos:pos + el.count]
        pos += el.count
        if len(rows) < el.count:
            raise ScannerError(f"{path}: element {el.name} has {len(rows)} of {el.count} entries; "
                               f"the file is truncated")
        if not any(p.is_list for p in el.properties):
            try:
                tokens = np.array(b" ".join(rows).split(), dtype=np.float64)
            except ValueError:
                raise ScannerError(f"{path}: element {el.name} holds a value that is not a number") from None
            if tokens.size != el.count * len(el.properties):
                raise ScannerError(f"{path}: element {el.name} has {tokens.size} values, expected "
                                   f"{el.count * len(el.properties)}")
            table = tokens.reshape(el.count, len(el.properties))
            for k, p in enumerate(el.properties):
                el.data[p.name] = _cast(table[:, k], p, el, path)
            continue
        columns: dict[str, list] = {p.name: [] for p in el.properties}
        try:
            for row in rows:
                tok = row.split()
                i = 0
                for p in el.properties:
                    if p.is_list:
                        n = int(tok[i])
                        columns[p.name].append(_cast(np.array(tok[i + 1:i + 1 + n], dtype=np.float64),
                                                     p, el, path))
                        i += 1 + n
                    else:
                        columns[p.name].append(float(tok[i]))
                        i += 1
                if i != len(tok):
                    raise ValueError(f"an entry has {len(tok)} values, expected {i}")
        except (ValueError, IndexError) as e:
            raise ScannerError(f"{path}: element {el.name}: {e}") from None
        for p in el.properties:
            el.data[p.name] = columns[p.name] if p.is_list else _cast(np.array(columns[p.name]), p, el, path)


def _cast(values: np.ndarray, p: PlyProperty, el: PlyElement, path: Path) -> np.ndarray:
    """ASCII values (float64) as the property's type; a non-integral or out-of-range integer is an error."""
    dtype = np.dtype(_TYPES[p.value_type])
    if dtype.kind in "iu" and values.size:
        info = np.iinfo(dtype)
        if not (np.isfinite(values).all() and (values == np.round(values)).all()
                and values.min() >= info.min and values.max() <= info.max):
            raise ScannerError(f"{path}: element {el.name}'s {p.name} holds a value that is not a "
                               f"{p.value_type}; the file is damaged")
    elif dtype == np.float32 and values.size and (np.abs(values[np.isfinite(values)]) > 3.4e38).any():
        raise ScannerError(f"{path}: element {el.name}'s {p.name} holds a value too large for a float")
    return values.astype(dtype)


def _read_binary(body: bytes, ply: PlyFile, path: Path) -> None:
    order = _FORMATS[ply.format]
    pos = 0
    for el in ply.elements.values():
        if not any(p.is_list for p in el.properties):
            dt = np.dtype([(p.name, order + _TYPES[p.value_type]) for p in el.properties])
            size = dt.itemsize * el.count
            if pos + size > len(body):
                raise ScannerError(f"{path}: element {el.name} is truncated")
            table = np.frombuffer(body, dtype=dt, count=el.count, offset=pos)
            for p in el.properties:
                el.data[p.name] = table[p.name].astype(_TYPES[p.value_type])
            pos += size
            continue
        fixed = _fixed_layout(body, pos, el, order, path)
        if fixed is not None:
            pos = fixed
            continue
        columns: dict[str, list] = {p.name: [] for p in el.properties}
        codes = [(p, order + np.dtype(_TYPES[p.count_type]).char if p.is_list else None,
                  np.dtype(_TYPES[p.value_type]).char) for p in el.properties]
        try:
            for _ in range(el.count):
                for p, count_fmt, value_char in codes:
                    if count_fmt is not None:
                        (n,) = struct.unpack_from(count_fmt, body, pos)
                        pos += struct.calcsize(count_fmt)
                        fmt = f"{order}{n}{value_char}"
                        columns[p.name].append(np.array(struct.unpack_from(fmt, body, pos),
                                                        dtype=_TYPES[p.value_type]))
                    else:
                        fmt = order + value_char
                        columns[p.name].append(struct.unpack_from(fmt, body, pos)[0])
                    pos += struct.calcsize(fmt)
        except struct.error:
            raise ScannerError(f"{path}: element {el.name} is truncated") from None
        for p in el.properties:
            el.data[p.name] = columns[p.name] if p.is_list else np.array(columns[p.name], dtype=_TYPES[p.value_type])


def _fixed_layout(body: bytes, pos: int, el: PlyElement, order: str, path: Path) -> int | None:
    """Read a binary element whose lists all have the length of its first entry's (every triangle
    mesh's faces) with one structured dtype; the position after it, or None if the lengths vary."""
    if el.count == 0:
        for p in el.properties:
            el.data[p.name] = [] if p.is_list else np.zeros(0, _TYPES[p.value_type])
        return pos
    dtype, at = [], pos
    for p in el.properties:
        if p.is_list:
            count_dt = np.dtype(order + _TYPES[p.count_type])
            if at + count_dt.itemsize > len(body):
                raise ScannerError(f"{path}: element {el.name} is truncated")
            n = int(np.frombuffer(body, count_dt, count=1, offset=at)[0])
            if n < 0:
                raise ScannerError(f"{path}: element {el.name} has a list of {n} entries")
            dtype += [(f"{p.name}__count", count_dt), (p.name, order + _TYPES[p.value_type], (n,))]
            at += count_dt.itemsize + n * np.dtype(_TYPES[p.value_type]).itemsize
        else:
            dtype.append((p.name, order + _TYPES[p.value_type]))
            at += np.dtype(_TYPES[p.value_type]).itemsize
    dt = np.dtype(dtype)
    if el.count and dt.itemsize == 0:
        raise ScannerError(f"{path}: element {el.name} has entries of no bytes")
    if pos + dt.itemsize * el.count > len(body):
        if el.count * max(dt.itemsize, 1) > len(body):   # a count no file of this size can hold
            raise ScannerError(f"{path}: element {el.name} declares {el.count} entries, more than the "
                               f"{len(body)} bytes after the header can hold; the file is damaged or truncated")
        return None                                         # lists of varying lengths, or truncated
    table = np.frombuffer(body, dtype=dt, count=el.count, offset=pos)
    lists = [p for p in el.properties if p.is_list]
    if any((table[f"{p.name}__count"] != table.dtype[p.name].shape[0]).any() for p in lists):
        return None
    for p in el.properties:
        el.data[p.name] = table[p.name].astype(_TYPES[p.value_type])   # lists: an (N, n) array
    return pos + dt.itemsize * el.count


def face_triangles(ply: PlyFile, path: Path) -> np.ndarray:
    """(T, 3) int64 triangles of the ``face`` element's vertex lists (polygons split into fans), checked
    against the vertex count; empty if there are no faces."""
    faces = ply.elements.get("face")
    vertex = ply.elements.get("vertex")
    n_vertices = 0 if vertex is None else vertex.count
    lists = None if faces is None else faces.list_data()
    if lists is None or len(lists) == 0:
        return np.zeros((0, 3), np.int64)
    if isinstance(lists, np.ndarray):               # every face has the same number of corners
        lengths = {lists.shape[1]}
    else:
        lengths = {len(f) for f in lists}
    if min(lengths) < 3:
        raise ScannerError(f"{path}: a face has {min(lengths)} corners; faces need at least 3")
    if isinstance(lists, np.ndarray):
        corners = lists.astype(np.int64)
        k = np.arange(1, corners.shape[1] - 1)
        tris = np.stack([np.repeat(corners[:, 0], len(k)), corners[:, k].ravel(), corners[:, k + 1].ravel()], 1)
    else:
        tris = np.array([(f[0], f[k], f[k + 1]) for f in lists for k in range(1, len(f) - 1)],
                        dtype=np.int64).reshape(-1, 3)
    if tris.size and (tris.min() < 0 or tris.max() >= n_vertices):
        raise ScannerError(f"{path}: a face refers to vertex {int(tris.max() if tris.max() >= n_vertices else tris.min())}"
                           f", but there are {n_vertices} vertices; the file is damaged")
    return tris


def read_ply_elements(path: str | os.PathLike) -> PlyFile:
    """Read every element of a PLY file (any format); unknown header lines are skipped.

    Raises
    ------
    ScannerError
        Not a PLY file, a malformed header, or a body shorter than the header says.
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            ply = _parse_header(f, path)
            body = f.read()
    except OSError as e:
        raise ScannerError(f"cannot read PLY {path}: {e}; check the path") from None
    with np.errstate(invalid="ignore", over="ignore"):    # a signalling NaN cast warns; values are checked by users
        if ply.format == "ascii":
            _read_ascii(body, ply, path)
        else:
            _read_binary(body, ply, path)
    return ply
