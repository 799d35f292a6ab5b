"""PLY mesh files: binary little-endian, metres, in the turntable frame.

:func:`write_ply` writes the project's output format: float32 vertex positions
and (optionally) normals, faces as ``list uchar int vertex_indices``, and
``comment`` lines in the header stating the units and the frame, so a file
found on its own still says what its numbers mean. The body is built with numpy
structured arrays, one ``tobytes`` per element, and the file is written
atomically. :func:`read_ply` reads those files directly and any other PLY
through Open3D.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calibration.atomic_io import atomic_path
from calibration.errors import ScannerError

UNITS_COMMENT = "units: metres"
FRAME_COMMENT = ("frame: turntable (origin on the rotation axis at the platform surface, "
                 "+z up the axis)")


@dataclass(eq=False)
class PlyMesh:
    """A mesh read from a PLY file.

    Attributes
    ----------
    vertices : (V, 3) float64
    triangles : (T, 3) int64
    normals : (V, 3) float64 or None
    comments : list of str
        The header's comment lines, without the ``comment`` keyword.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray | None = None
    comments: list[str] = field(default_factory=list)


def _check_comment(text: str) -> str:
    if "\n" in text or "\r" in text:
        raise ValueError(f"PLY comments must be single lines, got {text!r}")
    return text


def write_ply(path: str | os.PathLike, vertices: np.ndarray, triangles: np.ndarray,
              normals: np.ndarray | None = None, *, comments: Sequence[str] = (),
              frame_comment: str = FRAME_COMMENT) -> None:
    """Write a triangle mesh as binary little-endian PLY, atomically.

    Parameters
    ----------
    path : path-like
    vertices : (V, 3) array
        Positions in metres, stored as float32.
    triangles : (T, 3) int array
        Vertex indices, counter-clockwise seen from outside.
    normals : (V, 3) array, optional
        Unit vertex normals, stored as float32 ``nx, ny, nz``.
    comments : sequence of str
        Extra header comment lines (e.g. provenance), after the units and frame.
    frame_comment : str
        The frame line; the default names the turntable frame.
    """
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    t = np.asarray(triangles).reshape(-1, 3)
    if t.size and (t.min() < 0 or t.max() >= len(v)):
        raise ValueError(f"triangle indices must lie in [0, {len(v)}), got [{t.min()}, {t.max()}]")
    if len(v) >= 2**31:
        raise ValueError("too many vertices for int32 face indices")
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if normals is not None:
        n = np.asarray(normals).reshape(-1, 3)
        if len(n) != len(v):
            raise ValueError(f"{len(n)} normals for {len(v)} vertices")
        fields += [("nx", "<f4"), ("ny", "<f4"), ("nz", "<f4")]
    vert = np.empty(len(v), dtype=fields)
    vert["x"], vert["y"], vert["z"] = v.T
    if normals is not None:
        vert["nx"], vert["ny"], vert["nz"] = n.T
    face = np.empty(len(t), dtype=[("count", "u1"), ("index", "<i4", (3,))])
    face["count"] = 3
    face["index"] = t

    lines = ["ply", "format binary_little_endian 1.0", f"comment {_check_comment(UNITS_COMMENT)}",
             f"comment {_check_comment(frame_comment)}"]
    lines += [f"comment {_check_comment(c)}" for c in comments]
    lines.append(f"element vertex {len(v)}")
    lines += [f"property float {name}" for name, _ in fields]
    lines += [f"element face {len(t)}", "property list uchar int vertex_indices", "end_header"]
    header = ("\n".join(lines) + "\n").encode("ascii")
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(header)
        f.write(vert.tobytes())
        f.write(face.tobytes())


_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


def _read_header(f) -> tuple[str, list[str], list[tuple[str, int, list[list[str]]]]]:
    if f.readline().strip() != b"ply":
        raise ScannerError(f"{f.name} is not a PLY file (no 'ply' magic); check the path")
    fmt, comments, elements = "", [], []
    while True:
        line = f.readline()
        if not line:
            raise ScannerError(f"{f.name}: PLY header has no end_header; the file is truncated")
        words = line.decode("ascii", errors="replace").split()
        if not words:
            continue
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "comment":
            comments.append(line.decode("ascii", errors="replace").rstrip("\r\n")[len("comment "):])
        elif words[0] == "element":
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property":
            elements[-1][2].append(words[1:])
        elif words[0] == "end_header":
            return fmt, comments, elements


def _read_fast(path: Path) -> PlyMesh | None:
    """Binary little-endian files with fixed-size triangle lists (what write_ply writes), else None."""
    with open(path, "rb") as f:
        fmt, comments, elements = _read_header(f)
        if fmt != "binary_little_endian":
            return None
        arrays = {}
        for name, count, props in elements:
            dtype = []
            for p in props:
                if p[0] == "list":
                    if name != "face":
                        return None
                    dtype += [("count", "<" + _PLY_TYPES[p[1]]), ("index", "<" + _PLY_TYPES[p[2]], (3,))]
                else:
                    dtype.append((p[1], "<" + _PLY_TYPES[p[0]]))
            dt = np.dtype(dtype)
            raw = f.read(dt.itemsize * count)
            if len(raw) != dt.itemsize * count:
                return None  # polygons, or truncated: let Open3D judge
            data = np.frombuffer(raw, dtype=dt, count=count)
            if name == "face" and count and not (data["count"] == 3).all():
                return None
            arrays[name] = data
        if f.read(1):
            return None  # bytes left over: the layout was not what we assumed
    vert = arrays.get("vertex")
    if vert is None:
        return None
    v = np.stack([vert["x"], vert["y"], vert["z"]], axis=1).astype(np.float64)
    names = vert.dtype.names
    n = (np.stack([vert["nx"], vert["ny"], vert["nz"]], axis=1).astype(np.float64)
         if {"nx", "ny", "nz"} <= set(names) else None)
    face = arrays.get("face")
    t = face["index"].astype(np.int64) if face is not None else np.zeros((0, 3), dtype=np.int64)
    return PlyMesh(v, t, n, comments)


def read_ply(path: str | os.PathLike) -> PlyMesh:
    """Read a triangle mesh from a PLY file.

    Files in the layout :func:`write_ply` produces (binary little-endian,
    triangle faces) are parsed directly; any other PLY (ASCII, big-endian,
    polygons) is read with Open3D, which triangulates it.
    """
    path = Path(path)
    try:
        mesh = _read_fast(path)
    except (OSError, ValueError, KeyError, IndexError, UnicodeDecodeError) as e:
        raise ScannerError(f"cannot read PLY {path}: {e}; check the file") from None
    if mesh is not None:
        return mesh
    import open3d as o3d

    with open(path, "rb") as f:
        _, comments, _ = _read_header(f)
    legacy = o3d.io.read_triangle_mesh(str(path))
    v = np.asarray(legacy.vertices, dtype=np.float64)
    if len(v) == 0:
        raise ScannerError(f"cannot read PLY {path}: no vertices found; check the file")
    n = np.asarray(legacy.vertex_normals, dtype=np.float64) if legacy.has_vertex_normals() else None
    return PlyMesh(v, np.asarray(legacy.triangles, dtype=np.int64), n, comments)
