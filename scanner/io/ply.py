"""PLY mesh files: binary little-endian, metres, in the turntable frame.

:func:`write_ply` writes the project's output format: float32 vertex positions,
(optionally) normals and 8-bit sRGB colours (``uchar red, green, blue``), faces
as ``list uchar int vertex_indices``, and ``comment`` lines in the header
stating the units and the frame, so a file found on its own still says what
its numbers mean. The body is built with numpy structured arrays, one
``tobytes`` per element, and the file is written atomically. :func:`read_ply`
reads those files directly and any other PLY through Open3D.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from calibration.atomic_io import atomic_path
from calibration.errors import ScannerError
from scanner.io.mesh import Mesh, unit_in, unit_scale, units_comment

UNITS_COMMENT = units_comment("m")
FRAME_COMMENT = ("frame: turntable (origin on the rotation axis at the platform surface, "
                 "+z up the axis)")

#: A mesh read from a PLY file (the one mesh type of :mod:`scanner.io.mesh`).
PlyMesh = Mesh


def _check_comment(text: str) -> str:
    if "\n" in text or "\r" in text:
        raise ValueError(f"PLY comments must be single lines, got {text!r}")
    return text


def write_ply(path: str | os.PathLike, vertices: np.ndarray, triangles: np.ndarray,
              normals: np.ndarray | None = None, *, comments: Sequence[str] = (),
              frame_comment: str | None = FRAME_COMMENT, colours: np.ndarray | None = None,
              unit: str = "m") -> None:
    """Write a triangle mesh as binary little-endian PLY, atomically.

    Parameters
    ----------
    path : path-like
    vertices : (V, 3) array
        Positions in metres, stored as float32 (in ``unit``).
    triangles : (T, 3) int array
        Vertex indices, counter-clockwise seen from outside.
    normals : (V, 3) array, optional
        Unit vertex normals, stored as float32 ``nx, ny, nz``.
    comments : sequence of str
        Extra header comment lines (e.g. provenance), after the units and frame.
    frame_comment : str or None
        The frame line; the default names the turntable frame (None: no frame line).
    colours : (V, 3) uint8, optional
        sRGB vertex colours, stored as ``uchar red, green, blue``.
    unit : {"m", "mm"}
        The unit the positions are stored in (recorded in a comment).
    """
    scale = unit_scale(unit)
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
    if colours is not None:
        c = np.asarray(colours).reshape(-1, 3)
        if len(c) != len(v) or c.dtype != np.uint8:
            raise ValueError(f"colours must be ({len(v)}, 3) uint8, got {c.shape} {c.dtype}")
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vert = np.empty(len(v), dtype=fields)
    vert["x"], vert["y"], vert["z"] = (v / scale).T
    if normals is not None:
        vert["nx"], vert["ny"], vert["nz"] = n.T
    if colours is not None:
        vert["red"], vert["green"], vert["blue"] = c.T
    face = np.empty(len(t), dtype=[("count", "u1"), ("index", "<i4", (3,))])
    face["count"] = 3
    face["index"] = t

    lines = ["ply", "format binary_little_endian 1.0", f"comment {_check_comment(units_comment(unit))}"]
    if frame_comment is not None:
        lines.append(f"comment {_check_comment(frame_comment)}")
    lines += [f"comment {_check_comment(c)}" for c in comments]
    lines.append(f"element vertex {len(v)}")
    lines += [f"property {'uchar' if dt == 'u1' else 'float'} {name}" for name, dt in fields]
    lines += [f"element face {len(t)}", "property list uchar int vertex_indices", "end_header"]
    header = ("\n".join(lines) + "\n").encode("ascii")
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(header)
        f.write(vert.tobytes())
        f.write(face.tobytes())


def write_ply_mesh(path: str | os.PathLike, mesh: Mesh, *, unit: str = "m") -> None:
    """:func:`write_ply` of a :class:`~scanner.io.mesh.Mesh`, keeping its comments (and frame line)."""
    comments = [c for c in mesh.comments if unit_in([c]) is None]
    frame = None if any(c.startswith("frame:") for c in comments) else FRAME_COMMENT
    write_ply(path, mesh.vertices, mesh.triangles, mesh.normals, comments=comments, frame_comment=frame,
              colours=mesh.colours, unit=unit)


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
    c = None
    if {"red", "green", "blue"} <= set(names):
        c = np.stack([vert["red"], vert["green"], vert["blue"]], axis=1)
        if c.dtype != np.uint8:
            return None     # 16-bit or float colours: let Open3D convert them
    face = arrays.get("face")
    t = face["index"].astype(np.int64) if face is not None else np.zeros((0, 3), dtype=np.int64)
    return Mesh(v, t, n, comments, colours=c)


def read_ply(path: str | os.PathLike, *, default_unit: str = "m") -> Mesh:
    """Read a triangle mesh from a PLY file, in metres.

    Files in the layout :func:`write_ply` produces (binary little-endian,
    triangle faces) are parsed directly; any other PLY (ASCII, big-endian,
    polygons) is read with Open3D, which triangulates it. A ``units:`` comment
    (metres or millimetres) is honoured; without one, ``default_unit`` is assumed.
    """
    path = Path(path)
    try:
        mesh = _read_fast(path)
    except (OSError, ValueError, KeyError, IndexError, UnicodeDecodeError) as e:
        raise ScannerError(f"cannot read PLY {path}: {e}; check the file") from None
    if mesh is None:
        mesh = _read_open3d(path)
    unit = unit_in(mesh.comments)
    mesh.unit, mesh.unit_recorded = (unit, True) if unit else (default_unit, False)
    if mesh.unit != "m":
        mesh.vertices = mesh.vertices * unit_scale(mesh.unit)
    return mesh


def _read_open3d(path: Path) -> Mesh:
    import open3d as o3d

    with open(path, "rb") as f:
        _, comments, _ = _read_header(f)
    legacy = o3d.io.read_triangle_mesh(str(path))
    v = np.asarray(legacy.vertices, dtype=np.float64)
    if len(v) == 0:
        raise ScannerError(f"cannot read PLY {path}: no vertices found; check the file")
    n = np.asarray(legacy.vertex_normals, dtype=np.float64) if legacy.has_vertex_normals() else None
    c = None
    if legacy.has_vertex_colors():
        c = np.clip(np.rint(np.asarray(legacy.vertex_colors) * 255.0), 0, 255).astype(np.uint8)
    return Mesh(v, np.asarray(legacy.triangles, dtype=np.int64), n, comments, colours=c)
