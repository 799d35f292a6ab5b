"""STL files for slicers: binary, facet normals from the winding, units in the header.

STL stores each triangle on its own (a facet normal and three corners), with no
shared vertices, normals per vertex, colours or units. :func:`write_stl` writes
the binary form, with the unit and frame in the 80-byte header (which must not
begin with ``solid``, or some readers take the file for ASCII). :func:`read_stl`
reads binary and ASCII files and welds corners with identical coordinates back
into shared vertices, so a closed mesh written here is closed again when read.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from calibration.atomic_io import atomic_path
from calibration.errors import ScannerError
from scanner import __version__
from scanner.io.mesh import Mesh, file_mesh, unit_in, unit_scale, units_comment

_HEADER_BYTES = 80
_FACET = np.dtype([("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attribute", "<u2")])


def _header(unit: str) -> bytes:
    text = f"scanner {__version__} binary STL; {units_comment(unit)}; frame: turntable, +z up"
    return text.encode("ascii")[:_HEADER_BYTES].ljust(_HEADER_BYTES, b" ")


def write_stl(path: str | os.PathLike, mesh: Mesh, *, unit: str = "m") -> None:
    """Write ``mesh`` as binary STL in ``unit`` (``"mm"`` for most slicers), atomically."""
    scale = unit_scale(unit)
    corners = (mesh.vertices[mesh.triangles] / scale).astype(np.float32)  # (T, 3, 3)
    c = corners.astype(np.float64)
    normal = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.divide(normal, length, out=np.zeros_like(normal), where=length > 0)
    facets = np.zeros(len(corners), dtype=_FACET)
    facets["normal"] = normal
    facets["corners"] = corners
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(_header(unit))
        f.write(np.uint32(len(facets)).tobytes())
        f.write(facets.tobytes())


def _weld(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shared vertices and triangles from (T, 3, 3) corners: identical coordinates become one vertex."""
    flat = np.ascontiguousarray(corners.reshape(-1, 3))
    keys = flat.view(np.dtype((np.void, flat.dtype.itemsize * 3))).ravel()
    _, first, inverse = np.unique(keys, return_index=True, return_inverse=True)
    return flat[first].astype(np.float64), inverse.reshape(-1, 3).astype(np.int64)


def _read_ascii(data: bytes, path: Path) -> np.ndarray:
    words = data.decode("ascii", errors="replace").split()
    values = [words[i + 1: i + 4] for i, w in enumerate(words) if w == "vertex"]
    try:
        corners = np.array(values, dtype=np.float64)
    except ValueError:
        raise ScannerError(f"cannot read STL {path}: a 'vertex' line is not three numbers; check the file") from None
    if len(corners) % 3 or corners.ndim != 2 or corners.shape[1:] != (3,):
        raise ScannerError(f"cannot read STL {path}: {len(corners)} vertex lines are not whole triangles")
    return corners.reshape(-1, 3, 3)


def read_stl(path: str | os.PathLike, *, default_unit: str = "m") -> Mesh:
    """Read a binary or ASCII STL file, in metres (the header's unit, else ``default_unit``)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ScannerError(f"cannot read STL {path}: {e.strerror}; check the path") from None
    header = data[:_HEADER_BYTES].decode("ascii", errors="replace")
    count = int(np.frombuffer(data[80:84], "<u4")[0]) if len(data) >= 84 else -1
    if count >= 0 and len(data) == 84 + count * _FACET.itemsize:
        with np.errstate(invalid="ignore"):         # a signalling NaN warns when cast; it is refused below
            corners = np.frombuffer(data, _FACET, count=count, offset=84)["corners"].astype(np.float64)
    elif data.lstrip()[:5].lower() == b"solid":
        corners = _read_ascii(data, path)
        header = data.split(b"\n", 1)[0].decode("ascii", errors="replace")
    else:
        raise ScannerError(f"cannot read STL {path}: neither binary ({len(data)} bytes for "
                           f"{max(count, 0)} facets) nor ASCII; the file is damaged or truncated")
    if not np.isfinite(corners).all():
        raise ScannerError(f"cannot read STL {path}: it holds coordinates that are not finite numbers")
    recorded = unit_in([header])
    unit = recorded or default_unit
    vertices, triangles = _weld(corners)
    comments = [header.strip()] if header.strip() else []
    return file_mesh(path, vertices * unit_scale(unit), triangles, comments=comments, unit=unit,
                unit_recorded=recorded is not None)
