"""PLY mesh files: binary little-endian, metres, in the turntable frame.

:func:`write_ply` writes the project's output format: float32 vertex positions,
(optionally) normals and 8-bit sRGB colours (``uchar red, green, blue``), faces
as ``list uchar int vertex_indices``, and ``comment`` lines in the header
stating the units and the frame, so a file found on its own still says what
its numbers mean. The body is built with numpy structured arrays, one
``tobytes`` per element, and the file is written atomically. :func:`read_ply`
reads those and any other PLY (ASCII, big-endian, polygons) through
:mod:`scanner.io.ply_elements`.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from calibration.atomic_io import atomic_path
from calibration.errors import ScannerError
from scanner.io.mesh import Mesh, file_mesh, unit_in, unit_scale, units_comment
from scanner.io.ply_elements import face_triangles, read_ply_elements

log = logging.getLogger(__name__)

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


def _colours(vertex, path: Path) -> np.ndarray | None:
    """8-bit sRGB of ``red, green, blue`` (uchar as they are, ushort's top byte, floats in [0, 1])."""
    if not {"red", "green", "blue"} <= set(vertex.data):
        return None
    c = np.stack([vertex.data[k] for k in ("red", "green", "blue")], axis=1)
    if c.dtype == np.uint8:
        return c
    if c.dtype.kind == "f":
        if not np.isfinite(c).all():
            raise ScannerError(f"{path}: vertex colours that are not finite numbers; fix or remove them")
        c = c * 255.0 if c.max(initial=0) <= 1.0 else c
    elif c.dtype.itemsize == 2:
        c = c.astype(np.int64) >> 8
    return np.clip(np.rint(c), 0, 255).astype(np.uint8)


def read_ply(path: str | os.PathLike, *, default_unit: str = "m") -> Mesh:
    """Read a triangle mesh from a PLY file (ASCII or binary; polygons split into fans), in metres.

    A ``units:`` comment (metres or millimetres) is honoured; without one, ``default_unit`` is assumed.
    Parsing is :func:`scanner.io.ply_elements.read_ply_elements` (Open3D's reader crashes the process
    on some damaged files, so it is not used for files a user hands in).

    Raises
    ------
    ScannerError
        Not a PLY file, damaged or truncated, no vertices, coordinates or normals that are not
        finite numbers, or faces referring to vertices that do not exist.
    """
    path = Path(path)
    ply = read_ply_elements(path)
    vertex = ply.elements.get("vertex")
    if vertex is None or not {"x", "y", "z"} <= set(vertex.data):
        raise ScannerError(f"cannot read PLY {path}: it has no vertex element with x, y, z; check the file")
    with np.errstate(invalid="ignore"):             # a signalling NaN warns when cast; it is refused below
        v = np.stack([vertex.data[k] for k in "xyz"], axis=1).astype(np.float64)
    if not np.isfinite(v).all():
        raise ScannerError(f"cannot read PLY {path}: {int((~np.isfinite(v).all(axis=1)).sum())} vertices have "
                           f"coordinates that are not finite numbers; the file is damaged")
    n = None
    if {"nx", "ny", "nz"} <= set(vertex.data):
        with np.errstate(invalid="ignore"):
            n = np.stack([vertex.data[k] for k in ("nx", "ny", "nz")], axis=1).astype(np.float64)
        if not np.isfinite(n).all():
            n = None            # normals are derived data: drop unusable ones rather than the mesh
            log.warning("%s: non-finite vertex normals ignored", path)
    mesh = file_mesh(path, v, face_triangles(ply, path), n, list(ply.comments), colours=_colours(vertex, path))
    unit = unit_in(mesh.comments)
    mesh.unit, mesh.unit_recorded = (unit, True) if unit else (default_unit, False)
    if mesh.unit != "m":
        mesh.vertices = mesh.vertices * unit_scale(mesh.unit)
    return mesh
