"""Range-grid PLY files, as laser range scanners write them (Cyberware, Stanford's range images).

Such a file holds ``element vertex`` (the points, metres or the scanner's unit)
and ``element range_grid`` of ``num_cols x num_rows`` entries (from
``obj_info num_cols`` / ``num_rows``), each a list of 0 (no return) or 1 vertex
index; entry ``row * num_cols + col`` is pixel (row, col). The grid is the
scan's own organisation: it gives neighbours (so connectivity and normals) and
where the scan ends. Header lines that are not PLY keywords (``bye`` in some of
Stanford's files) are skipped (:mod:`scanner.io.ply_elements`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calibration.errors import ScannerError
from scanner.io.ply_elements import PlyFile, read_ply_elements


@dataclass(eq=False)
class RangeGrid:
    """An organised range image read from a file.

    Attributes
    ----------
    points : (H, W, 3) float64
        In the file's frame; NaN where there is no return.
    valid : (H, W) bool
    confidence : (H, W) float32 or None
        The file's per-vertex ``confidence`` property, if it has one.
    obj_info : dict
    path : Path
    """

    points: np.ndarray
    valid: np.ndarray
    confidence: np.ndarray | None
    obj_info: dict[str, str] = field(default_factory=dict)
    path: Path | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return self.valid.shape

    @property
    def count(self) -> int:
        return int(self.valid.sum())


def _grid_size(ply: PlyFile, path: Path) -> tuple[int, int]:
    try:
        return int(ply.obj_info["num_rows"]), int(ply.obj_info["num_cols"])
    except (KeyError, ValueError):
        raise ScannerError(f"{path} has a range_grid but no 'obj_info num_cols'/'num_rows' lines; "
                           f"it cannot be read as a range image") from None


def is_range_grid(ply: PlyFile) -> bool:
    """The file holds a ``range_grid`` element."""
    return "range_grid" in ply.elements


def range_grid_from_ply(ply: PlyFile, path: Path) -> RangeGrid:
    """The range grid of a parsed PLY file (:func:`scanner.io.ply_elements.read_ply_elements`)."""
    vertex = ply.elements.get("vertex")
    grid_el = ply.elements.get("range_grid")
    if vertex is None or grid_el is None:
        raise ScannerError(f"{path} has no vertex or range_grid element; it is not a range-grid PLY")
    if not {"x", "y", "z"} <= set(vertex.data):
        raise ScannerError(f"{path}: the vertices have no x, y, z properties")
    rows, cols = _grid_size(ply, path)
    if grid_el.count != rows * cols:
        raise ScannerError(f"{path}: range_grid has {grid_el.count} entries but num_cols x num_rows is "
                           f"{cols} x {rows} = {rows * cols}")
    lists = grid_el.list_data(())
    if lists is None:
        raise ScannerError(f"{path}: range_grid has no list of vertex indices")
    xyz = np.stack([vertex.data[k] for k in "xyz"], axis=1).astype(np.float64)
    lengths = np.fromiter((len(x) for x in lists), dtype=np.int64, count=len(lists))
    if lengths.max(initial=0) > 1:
        raise ScannerError(f"{path}: a range_grid entry lists {lengths.max()} vertices; only 0 or 1 are "
                           f"range-image pixels")
    where = np.flatnonzero(lengths == 1)
    index = np.array([lists[i][0] for i in where], dtype=np.int64)
    if index.size and (index.min() < 0 or index.max() >= len(xyz)):
        raise ScannerError(f"{path}: range_grid refers to vertex {index.max()} of {len(xyz)}")
    points = np.full((rows * cols, 3), np.nan)
    points[where] = xyz[index]
    valid = np.zeros(rows * cols, dtype=bool)
    valid[where] = np.isfinite(xyz[index]).all(axis=1)
    confidence = None
    if "confidence" in vertex.data:
        confidence = np.zeros(rows * cols, np.float32)
        confidence[where] = vertex.data["confidence"][index]
        confidence = confidence.reshape(rows, cols)
    return RangeGrid(points.reshape(rows, cols, 3), valid.reshape(rows, cols), confidence,
                     dict(ply.obj_info), path)


def read_range_grid(path: str | os.PathLike) -> RangeGrid:
    """Read a range-grid PLY file (ASCII or binary).

    Raises
    ------
    ScannerError
        The file is not a PLY file, has no range grid, or its grid does not match its header.
    """
    path = Path(path)
    return range_grid_from_ply(read_ply_elements(path), path)
