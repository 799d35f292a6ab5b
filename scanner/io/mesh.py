"""Triangle meshes in files: one type, and reading and writing by the file's extension.

:class:`Mesh` is what every format here reads into and writes from: vertices in
metres, triangles, and optional per-vertex normals and colours (8-bit sRGB, as
PLY, OBJ and most viewers expect; glTF's linear colours are converted on the
way in and out). :func:`write_mesh` and :func:`read_mesh` choose the format from
the extension:

=========  ===========================================================  ==============================
extension  format                                                       units recorded
=========  ===========================================================  ==============================
``.ply``   binary little-endian PLY, normals and ``uchar`` colours      ``comment units: ...``
``.stl``   binary STL (for slicers; no normals or colours per vertex)   in the 80-byte header
``.obj``   Wavefront OBJ with ``v x y z r g b`` colours, ``vn``, a      ``# units: ...`` comment
           ``.mtl`` beside it with a neutral material
``.glb``   binary glTF 2.0 (for the web), ``COLOR_0`` and ``NORMAL``    metres, by the glTF standard
=========  ===========================================================  ==============================

``unit="mm"`` writes millimetres (for slicers that expect them) and records it;
a file that records its units is read back in metres. A file that does not (an
STL from elsewhere) is taken to be in ``default_unit``.

Why the formats are written here rather than with trimesh or Open3D: every
file is written atomically (:mod:`calibration.atomic_io`) and says its units
and frame, which neither library's writers do (trimesh's STL header is its own
text, Open3D writes no units anywhere); each format is a few numpy structured
arrays. Tests read every file back with a second library (Open3D, trimesh,
numpy-stl, pygltflib).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calibration.errors import ScannerError

#: Length units a mesh file may be written in, in metres.
UNITS_M = {"m": 1.0, "mm": 1e-3}
_UNIT_WORDS = {"m": "metres", "mm": "millimetres"}
_UNIT_RE = re.compile(r"\bunits?:\s*(metres|meters|millimetres|millimeters|mm|m)\b", re.IGNORECASE)

#: Extensions :func:`read_mesh` and :func:`write_mesh` know.
FORMATS = (".ply", ".stl", ".obj", ".glb")


@dataclass(eq=False)
class Mesh:
    """A triangle mesh, in metres.

    Attributes
    ----------
    vertices : (V, 3) float64
        Metres.
    triangles : (T, 3) int64
        Counter-clockwise seen from outside.
    normals : (V, 3) float64 or None
        Unit vertex normals.
    comments : list of str
        Free text the file carried (PLY comments, OBJ comments, ...), e.g. its frame.
    colours : (V, 3) uint8 or None
        Per-vertex sRGB colour.
    unit : str
        The unit the file was written in (``"m"`` or ``"mm"``); the arrays are in metres regardless.
    unit_recorded : bool
        The file said its unit (False: ``default_unit`` was assumed).
    """

    vertices: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray | None = None
    comments: list[str] = field(default_factory=list)
    colours: np.ndarray | None = None
    unit: str = "m"
    unit_recorded: bool = True

    def __post_init__(self) -> None:
        self.vertices = np.asarray(self.vertices, dtype=np.float64).reshape(-1, 3)
        self.triangles = np.asarray(self.triangles, dtype=np.int64).reshape(-1, 3)
        n = len(self.vertices)
        if self.triangles.size and (self.triangles.min() < 0 or self.triangles.max() >= n):
            raise ValueError(f"triangle indices must lie in [0, {n}), got "
                             f"[{self.triangles.min()}, {self.triangles.max()}]")
        if self.normals is not None:
            self.normals = np.asarray(self.normals, dtype=np.float64).reshape(-1, 3)
            if len(self.normals) != n:
                raise ValueError(f"{len(self.normals)} normals for {n} vertices")
        if self.colours is not None:
            c = np.asarray(self.colours)
            if c.dtype != np.uint8:
                raise ValueError(f"colours must be uint8 sRGB, got {c.dtype}")
            self.colours = c.reshape(-1, 3)
            if len(self.colours) != n:
                raise ValueError(f"{len(self.colours)} colours for {n} vertices")

    @property
    def bounds_m(self) -> tuple[np.ndarray, np.ndarray]:
        """Lowest and highest corner of the bounding box, metres."""
        if len(self.vertices) == 0:
            return np.zeros(3), np.zeros(3)
        return self.vertices.min(axis=0), self.vertices.max(axis=0)


def file_mesh(path: str | os.PathLike, *args, **kwargs) -> Mesh:
    """A :class:`Mesh` read from ``path``: what the file holds that a mesh cannot be (indices out of
    range, counts that disagree, coordinates that are not finite numbers) is a :class:`ScannerError`
    naming the file, not a ValueError."""
    try:
        mesh = Mesh(*args, **kwargs)
    except ValueError as e:
        raise ScannerError(f"cannot read {path}: {e}; the file is damaged") from None
    if not np.isfinite(mesh.vertices).all():
        raise ScannerError(f"cannot read {path}: {int((~np.isfinite(mesh.vertices).all(axis=1)).sum())} vertices "
                           f"have coordinates that are not finite numbers; the file is damaged")
    if mesh.normals is not None and not np.isfinite(mesh.normals).all():
        mesh.normals = None      # derived data: drop unusable normals rather than the mesh
    return mesh


def unit_scale(unit: str) -> float:
    """Metres per ``unit`` (``"m"`` or ``"mm"``); anything else is a :class:`ScannerError`."""
    if unit not in UNITS_M:
        raise ScannerError(f"unknown unit {unit!r}; use one of {', '.join(UNITS_M)}")
    return UNITS_M[unit]


def units_comment(unit: str) -> str:
    """The text recording ``unit`` in a file (``"units: metres"``)."""
    unit_scale(unit)
    return f"units: {_UNIT_WORDS[unit]}"


def unit_in(texts) -> str | None:
    """The unit a file's comments or header record (``"m"``, ``"mm"``), or None."""
    for text in texts:
        m = _UNIT_RE.search(text)
        if m:
            return "mm" if m.group(1).lower().startswith("mil") or m.group(1).lower() == "mm" else "m"
    return None


def mesh_format(path: str | os.PathLike) -> str:
    """The format (``".ply"``, ...) of ``path`` by its extension; an unknown one is a :class:`ScannerError`."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise ScannerError(f"{Path(path).name}: unknown mesh format {suffix or '(no extension)'!r}; "
                           f"use one of {', '.join(FORMATS)}")
    return suffix


def write_mesh(path: str | os.PathLike, mesh: Mesh, *, unit: str = "m") -> None:
    """Write ``mesh`` in the format of ``path``'s extension, in ``unit`` (``"m"`` or ``"mm"``), atomically."""
    from scanner.io import glb, obj, ply, stl

    fmt = mesh_format(path)
    unit_scale(unit)
    writer = {".ply": ply.write_ply_mesh, ".stl": stl.write_stl, ".obj": obj.write_obj, ".glb": glb.write_glb}[fmt]
    writer(path, mesh, unit=unit)


def read_mesh(path: str | os.PathLike, *, default_unit: str = "m") -> Mesh:
    """Read a PLY, STL, OBJ or GLB mesh, in metres.

    Parameters
    ----------
    path : path-like
    default_unit : {"m", "mm"}
        The unit of a file that does not record one (most STL files from elsewhere are millimetres).

    Raises
    ------
    ScannerError
        The file is missing, of an unknown format, damaged, or uses a feature not read here; the
        message names the file and the problem.
    """
    from scanner.io import glb, obj, ply, stl

    path = Path(path)
    fmt = mesh_format(path)
    unit_scale(default_unit)
    if not path.is_file():
        raise ScannerError(f"mesh file {path} does not exist; check the path")
    reader = {".ply": ply.read_ply, ".stl": stl.read_stl, ".obj": obj.read_obj, ".glb": glb.read_glb}[fmt]
    mesh = reader(path) if fmt == ".glb" else reader(path, default_unit=default_unit)
    if len(mesh.vertices) == 0:
        raise ScannerError(f"{path} holds no vertices; check the file")
    return mesh
