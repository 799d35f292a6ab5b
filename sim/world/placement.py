"""Loading a user's object mesh and placing it on the simulated turntable.

:func:`load_object_mesh` reads PLY, OBJ or STL and turns every way a file can
be unusable into a :class:`~sim.errors.SimObjectError` that names the file, the
problem and the fix (Open3D itself often returns an empty mesh and only prints
a warning). :func:`place_object` moves the mesh rigidly into the turntable
frame: standing on the platform (min z = 0) and centred on the axis.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np
import open3d as o3d

from calibration import frames
from sim.errors import SimObjectError

log = logging.getLogger(__name__)

SUPPORTED_EXTENSIONS = (".ply", ".obj", ".stl")


def _check_header(path: Path, data_head: bytes, size: int) -> str | None:
    """A reason why the file cannot be a mesh of its extension, or None."""
    ext = path.suffix.lower()
    if ext == ".ply" and not data_head.startswith(b"ply"):
        return "does not start with the PLY magic 'ply' (corrupt or not a PLY file)"
    if ext == ".stl" and not data_head.lstrip().lower().startswith(b"solid"):
        if size < 84:
            return f"is {size} bytes, too short for a binary STL (corrupt or not an STL file)"
        n = int.from_bytes(data_head[80:84], "little")
        if size != 84 + 50 * n:
            return (f"is not a valid binary STL: its header announces {n} triangles "
                    f"({84 + 50 * n} bytes) but the file has {size} bytes")
    if ext == ".obj" and b"\0" in data_head:
        return "contains binary data (corrupt or not a text OBJ file)"
    return None


def load_object_mesh(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh from a .ply, .obj or .stl file.

    Parameters
    ----------
    path : path-like
        The mesh file. Units are taken to be metres.

    Returns
    -------
    vertices : (N, 3) float64
    triangles : (M, 3) int32

    Raises
    ------
    SimObjectError
        The file is missing, a directory, of an unsupported type, empty,
        corrupt, has no triangles, has non-finite coordinates or no area.
    """
    path = Path(path)
    fix_format = "export the object as a triangle mesh in .ply, .obj or .stl"
    if not path.exists():
        raise SimObjectError(f"object mesh {path} does not exist; check the path")
    if path.is_dir():
        raise SimObjectError(f"object mesh {path} is a directory, not a file; {fix_format}")
    if path.suffix.lower() not in SUPPORTED_EXTENSIONS:
        raise SimObjectError(f"object mesh {path} has unsupported type '{path.suffix}'; {fix_format}")
    size = path.stat().st_size
    if size == 0:
        raise SimObjectError(f"object mesh {path} is empty (0 bytes); {fix_format} again")
    with open(path, "rb") as f:
        head = f.read(256)
    reason = _check_header(path, head, size)
    if reason:
        raise SimObjectError(f"object mesh {path} {reason}; {fix_format} again")
    try:
        with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
            mesh = o3d.io.read_triangle_mesh(str(path))
    except Exception as e:  # open3d raises RuntimeError for some malformed files
        raise SimObjectError(f"cannot read object mesh {path}: {e}; {fix_format} again") from None
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    triangles = np.asarray(mesh.triangles, dtype=np.int64)
    if len(vertices) == 0:
        raise SimObjectError(f"cannot read object mesh {path}: no vertices could be read "
                             f"(corrupt or truncated file); {fix_format} again")
    if len(triangles) == 0:
        raise SimObjectError(f"object mesh {path} has {len(vertices)} vertices but no triangles "
                             f"(a point cloud?); reconstruct a surface and {fix_format}")
    if triangles.min() < 0 or triangles.max() >= len(vertices):
        raise SimObjectError(f"object mesh {path} has triangles referring to missing vertices; "
                             f"repair the mesh (e.g. in MeshLab) and export it again")
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise SimObjectError(f"object mesh {path} has {int(bad.sum())} vertices with NaN or infinite "
                             f"coordinates; repair the mesh and export it again")
    tri = vertices[triangles]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    if not area > 0.0:
        extent = vertices.max(axis=0) - vertices.min(axis=0)
        raise SimObjectError(f"object mesh {path} is degenerate: its triangles have no area "
                             f"(extent {extent.tolist()} m); export the real object")
    if not mesh.is_watertight():
        log.warning("object mesh %s is not watertight; the simulation renders it as is", path)
    log.info("loaded object mesh %s: %d vertices, %d triangles", path, len(vertices), len(triangles))
    return vertices, triangles.astype(np.int32)


def _unit_hint(size_m: np.ndarray, radius_m: float, height_m: float, working_radius_m: float,
               working_height_m: float) -> str:
    """How to fix an oversized object: a unit conversion if it is implausibly large for metres."""
    if max(radius_m, height_m) > 1.0:
        for scale, unit in ((0.001, "millimetres"), (0.01, "centimetres"), (0.0254, "inches")):
            if 0.005 <= max(radius_m, height_m) * scale <= 1.0:
                hint = f"is the mesh in {unit}? scale it by {scale:g} to metres"
                if radius_m * scale > working_radius_m or height_m * scale > working_height_m:
                    s = size_m * scale * 1000
                    hint += (f" (even then it is {s[0]:.0f} x {s[1]:.0f} x {s[2]:.0f} mm, "
                             f"too large for the working volume)")
                return hint
    return "scale the mesh down (units are metres) or use a smaller object"


def place_object(vertices: np.ndarray, triangles: np.ndarray, *, up: str = "z",
                 working_radius_m: float, working_height_m: float, source: str | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stand a mesh on the turntable: rigidly, centred on the axis, bottom on the platform.

    Parameters
    ----------
    vertices : (N, 3) array
        Metres, in the mesh's own frame.
    triangles : (M, 3) int array
    up : {"z", "y"}
        The mesh's up axis. A y-up mesh is first rotated by +90 deg about x
        (+y becomes +z, +z becomes -y; a proper rotation, never a mirror).
    working_radius_m, working_height_m : float
        The scanner's working volume: a cylinder about the axis, from the platform up.
    source : str, optional
        Where the mesh came from (its file), for error messages.

    Returns
    -------
    vertices : (N, 3) float64
        In the turntable frame, same order as the input; the axis-aligned
        bounding box is centred on the axis in x, y and its min z is 0.
    triangles : (M, 3) int32
        Unchanged.
    object_from_input : (4, 4) array
        The rigid transform applied (turntable frame from the mesh's frame).

    Raises
    ------
    SimObjectError
        ``up`` is not "z" or "y", or the placed object exceeds the working volume.
    """
    what = "object" if source is None else f"object mesh {source}"
    if up not in ("z", "y"):
        raise SimObjectError(f"unknown up axis {up!r} for the {what}; use up='z' or up='y'")
    v = np.asarray(vertices, dtype=np.float64)
    rotation = np.eye(3) if up == "z" else frames.rotation_about_axis(np.array([1.0, 0, 0]), np.pi / 2)
    rotated = v @ rotation.T
    lo, hi = rotated.min(axis=0), rotated.max(axis=0)
    shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    object_from_input = frames.make_transform(rotation, shift)
    placed = rotated + shift
    radius = float(np.hypot(placed[:, 0], placed[:, 1]).max())
    height = float(placed[:, 2].max())
    if radius > working_radius_m or height > working_height_m:
        size = (hi - lo) * 1000.0
        raise SimObjectError(
            f"{what} is {size[0]:.1f} x {size[1]:.1f} x {size[2]:.1f} mm (radius {radius * 1000:.1f} mm "
            f"from the axis, height {height * 1000:.1f} mm) but the working volume is radius "
            f"{working_radius_m * 1000:.0f} mm, height {working_height_m * 1000:.0f} mm; "
            f"{_unit_hint(hi - lo, radius, height, working_radius_m, working_height_m)}")
    return placed, np.asarray(triangles, dtype=np.int32), object_from_input
