"""Range scans from files of any scanner, as :class:`~scanner.geometry.range_scan.RangeScan` grids.

* **Range-grid PLYs** (Cyberware, Stanford's range images): the grid gives the
  connectivity (:func:`scanner.geometry.virtual_view.grid_mesh`), so normals
  and the edge of the scan.
* **PLY meshes** (faces): taken as one view of the surface.
* **PLY point clouds** (no faces): triangulated on their view plane.
* **This project's range scans** (``.npz`` in a session's ``scans/``): as they are.

The first three are resampled in a virtual camera along the direction the
surface faces (:mod:`scanner.geometry.virtual_view`); the virtual camera's
pose in the file's frame is kept, so poses are reported for the file.
Initial poses may come from a JSON file of 4x4 matrices (a list in the order
of the scans, or an object by file name) or a Stanford ``.conf``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from calibration.errors import ScannerError
from scanner.geometry.range_scan import RangeScan
from scanner.geometry.virtual_view import grid_mesh, point_cloud_mesh, view_direction, view_of_mesh
from scanner.io.ply_elements import read_ply_elements
from scanner.io.range_grid import is_range_grid, range_grid_from_ply
from scanner.io.stanford_conf import read_conf


@dataclass(eq=False)
class ScanInput:
    """One scan to merge.

    Attributes
    ----------
    name : str
        The file's name (or the session's label), as reports and pose files name it.
    scan : RangeScan
        ``turntable_from_camera`` is the pose in the *file's* frame (the virtual camera's, for resampled files).
    file_from_camera : (4, 4) array
        The camera's pose in the file's frame (identity for this project's own scans).
    source : str
        "range_grid", "mesh", "point_cloud" or "range_scan".
    """

    name: str
    scan: RangeScan
    file_from_camera: np.ndarray
    source: str


def _sample_spacing(points: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    pts = points[:: max(1, len(points) // 20000)]
    d, _ = cKDTree(points).query(pts, k=2)
    return float(np.median(d[:, 1]))


def load_ply_scan(path: str | os.PathLike, *, pixel_m: float | None = None) -> ScanInput:
    """A PLY file (range grid, mesh or point cloud) as a range scan in a virtual camera.

    ``pixel_m`` is the resampling pixel at the scan; default the file's own sample spacing
    (the smaller of its grid steps, or the median nearest-neighbour distance).
    """
    path = Path(path)
    ply = read_ply_elements(path)
    if is_range_grid(ply):
        grid = range_grid_from_ply(ply, path)
        if grid.count < 10:
            raise ScannerError(f"{path} has only {grid.count} range-grid points; it is empty")
        p = np.where(grid.valid[..., None], grid.points, np.nan)
        steps = [np.linalg.norm(p[:, 1:] - p[:, :-1], axis=-1), np.linalg.norm(p[1:] - p[:-1], axis=-1)]
        spacing = min(float(np.nanmedian(s)) for s in steps if np.isfinite(s).any())
        vertices, triangles = grid_mesh(grid.points, grid.valid)
        conf = grid.confidence[grid.valid] if grid.confidence is not None else None
        source = "range_grid"
    else:
        vertex = ply.elements.get("vertex")
        if vertex is None or not {"x", "y", "z"} <= set(vertex.data) or vertex.count < 10:
            raise ScannerError(f"{path} has no vertices (x, y, z) to merge; give a range scan, mesh or point cloud")
        vertices = np.stack([vertex.data[k] for k in "xyz"], axis=1).astype(np.float64)
        vertices = vertices[np.isfinite(vertices).all(axis=1)]
        spacing = _sample_spacing(vertices)
        conf = None
        faces = ply.elements.get("face")
        lists = next((v for v in faces.data.values() if isinstance(v, list)), None) if faces is not None else None
        if lists:
            tris = []
            for face in lists:  # fan-triangulate polygons
                tris += [(face[0], face[k], face[k + 1]) for k in range(1, len(face) - 1)]
            triangles = np.array(tris, dtype=np.int64).reshape(-1, 3)
            source = "mesh"
        else:
            import open3d as o3d

            pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(vertices))
            pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(20))
            n = np.asarray(pcd.normals)
            axis = np.linalg.svd(n.T @ n)[2][0]
            triangles = point_cloud_mesh(vertices, axis)
            source = "point_cloud"
    if len(triangles) == 0:
        raise ScannerError(f"{path}: no surface could be made of its points; is it a range scan?")
    view = view_of_mesh(vertices, triangles, pixel_m=pixel_m or spacing, direction=view_direction(vertices, triangles),
                        vertex_confidence=conf)
    return ScanInput(path.name, view.scan, view.file_from_camera, source)


def load_scan(path: str | os.PathLike, *, pixel_m: float | None = None) -> ScanInput:
    """A PLY file or one of this project's ``.npz`` range scans."""
    path = Path(path)
    if not path.exists():
        raise ScannerError(f"scan {path} does not exist")
    if path.suffix.lower() == ".npz":
        scan = RangeScan.load(path)
        return ScanInput(path.name, scan, np.eye(4), "range_scan")
    if path.suffix.lower() == ".ply":
        return load_ply_scan(path, pixel_m=pixel_m)
    raise ScannerError(f"{path}: merge reads PLY files (range grids, meshes, point clouds), this project's .npz "
                       f"range scans, or session folders")


def read_initial_poses(path: str | os.PathLike, names: Sequence[str]) -> list[np.ndarray]:
    """``world_from_file`` per scan from a JSON file or a Stanford ``.conf``, matched by file name.

    JSON: ``{"poses": [M, ...]}`` or ``[M, ...]`` in the scans' order, or ``{"poses": {name: M}}`` /
    ``{name: M}`` by name; each ``M`` a 4x4 matrix (rows).
    """
    path = Path(path)
    if path.suffix.lower() == ".conf":
        by_name = read_conf(path)
    else:
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            raise ScannerError(f"cannot read poses {path}: {e}") from None
        data = data.get("poses", data) if isinstance(data, dict) else data
        if isinstance(data, list):
            if len(data) != len(names):
                raise ScannerError(f"{path} has {len(data)} poses for {len(names)} scans; give one per scan, "
                                   f"in order")
            by_name = dict(zip(names, data))
        elif isinstance(data, dict):
            by_name = data
        else:
            raise ScannerError(f"{path}: poses must be a list of 4x4 matrices or an object by file name")
    out = []
    for name in names:
        if name not in by_name:
            raise ScannerError(f"{path} has no pose for {name}; it names {', '.join(sorted(by_name)[:5])}...")
        m = np.asarray(by_name[name], dtype=float)
        if m.shape != (4, 4) or not np.isfinite(m).all():
            raise ScannerError(f"{path}: the pose of {name} is not a 4x4 matrix")
        out.append(m)
    return out
