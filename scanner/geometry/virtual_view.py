"""Range scans from another scanner's files: a range grid, a mesh or a point cloud seen by a virtual camera.

Registration and fusion work on organised :class:`RangeScan` grids behind a
pinhole camera (fusion integrates projectively). A scan from another
scanner has its own organisation (a Cyberware range grid is close to
orthographic along its sweep) or none (a point cloud), so it is resampled:

1. it is made a triangle mesh: a range grid by its grid connectivity
   (:func:`grid_mesh`: two triangles per 2x2 cell, none across a gap or a
   depth step), a point cloud by a Delaunay triangulation of its projection
   on the view plane with long edges dropped (:func:`point_cloud_mesh`), a
   mesh as it is;
2. the *view direction* (towards the sensor) is the mean of the triangles'
   area-weighted normals, oriented so that most face it: a range image's
   surfaces face its sensor;
3. a virtual pinhole camera looks along that direction from
   ``distance_factor`` times the scan's extent (nearly orthographic) with a
   pixel footprint of ``pixel_m`` at the scan, and the mesh is ray-cast into it
   (Open3D's ``RaycastingScene``): every pixel gets the point of the surface
   it sees, so the scan edges and holes are kept as they are.

The result gives points, normals (from the new grid) and a confidence (the
incidence on the virtual ray, times the file's confidence if it has one) in
the virtual camera's frame, and ``file_from_camera``, the virtual camera's pose
in the file's frame, to turn poses back into the file's frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.spatial import Delaunay, QhullError

from calibration import frames
from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from scanner.geometry.grid_normals import grid_normals
from scanner.geometry.range_scan import RangeScan


@dataclass(eq=False)
class VirtualView:
    """A scan resampled in a virtual camera.

    Attributes
    ----------
    scan : RangeScan
        Points in the virtual camera's frame; ``turntable_from_camera`` is ``file_from_camera``.
    file_from_camera : (4, 4) array
        The virtual camera's pose in the frame of the file the scan came from.
    direction : (3,) array
        The view direction in the file's frame (from the surface towards the sensor).
    """

    scan: RangeScan
    file_from_camera: np.ndarray
    direction: np.ndarray


def grid_mesh(points: np.ndarray, valid: np.ndarray, *, max_edge_factor: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) and triangles (T, 3) of an organised grid: two triangles per 2x2 cell.

    A triangle is made only where its three pixels are valid and no edge is
    longer than ``max_edge_factor`` times the grid's median neighbour spacing
    (so none spans a gap or a depth step). Vertex ``k`` is the ``k``-th valid pixel in row order.
    """
    h, w = valid.shape
    index = np.full((h, w), -1, dtype=np.int64)
    index[valid] = np.arange(int(valid.sum()))
    p = np.where(valid[..., None], points, np.nan).astype(np.float64)
    steps = [np.linalg.norm(p[:, 1:] - p[:, :-1], axis=-1), np.linalg.norm(p[1:] - p[:-1], axis=-1)]
    spacing = np.nanmedian(np.concatenate([s[np.isfinite(s)] for s in steps])) if valid.sum() > 1 else np.nan
    if not np.isfinite(spacing):
        return p[valid], np.zeros((0, 3), dtype=np.int64)
    a, b, c, d = index[:-1, :-1], index[:-1, 1:], index[1:, :-1], index[1:, 1:]  # c d below a b
    tris = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)])
    tris = tris[(tris >= 0).all(axis=1)]
    v = p[valid]
    e = np.stack([np.linalg.norm(v[tris[:, i]] - v[tris[:, (i + 1) % 3]], axis=1) for i in range(3)], 1)
    return v, tris[e.max(axis=1) <= max_edge_factor * spacing]


def _view_basis(direction: np.ndarray) -> np.ndarray:
    """Rotation whose z axis is ``-direction`` (the camera looks at the surface)."""
    z = -direction / np.linalg.norm(direction)
    helper = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=1)


def point_cloud_mesh(points: np.ndarray, direction: np.ndarray, *,
                     max_edge_factor: float = 3.0) -> np.ndarray:
    """Triangles (T, 3) over a single-view point cloud: Delaunay on the plane across ``direction``."""
    r = _view_basis(np.asarray(direction, float))
    uv = (np.asarray(points, float) @ r)[:, :2]
    try:
        tri = Delaunay(uv).simplices.astype(np.int64)
    except QhullError:
        return np.zeros((0, 3), dtype=np.int64)
    e = np.stack([np.linalg.norm(points[tri[:, i]] - points[tri[:, (i + 1) % 3]], axis=1) for i in range(3)], 1)
    return tri[e.max(axis=1) <= max_edge_factor * np.median(e)]


def view_direction(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """The direction the sensor saw the mesh from, unit (3,).

    The axis is the area-weighted mean normal (a range image's surfaces face
    its sensor). Its sign cannot come from the winding, which a file may have
    either way; it is chosen so that the normals diverge, ``sum area (p - c) . n > 0``
    about the centroid ``c``: a solid object's surface seen from outside bulges
    towards the sensor (true of a sphere cap, a cylinder, most of any object).
    """
    v, t = np.asarray(vertices, float), np.asarray(triangles, np.int64)
    n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])  # length = 2 * area
    area = np.linalg.norm(n, axis=1)
    keep = area > 0
    n, area, centre_of = n[keep], area[keep], v[t[keep]].mean(axis=1)
    if len(n) == 0:
        raise ScannerError("the scan's surface has no area; it is not a range scan")
    unit = n / area[:, None]
    mean = (unit * np.sign(unit @ (n.sum(axis=0) + 1e-30))[:, None] * area[:, None]).sum(axis=0)
    if np.linalg.norm(mean) == 0:
        raise ScannerError("the scan's surface faces no direction; it is not a single-view scan")
    mean /= np.linalg.norm(mean)
    # Orient each normal to the mean's side, then pick the sign of the divergence about the centroid.
    oriented = unit * np.sign(unit @ mean)[:, None]
    c = np.average(centre_of, axis=0, weights=area)
    divergence = float(np.sum(area * np.einsum("ij,ij->i", centre_of - c, oriented)))
    return mean if divergence >= 0 else -mean


def view_of_mesh(vertices: np.ndarray, triangles: np.ndarray, *, pixel_m: float,
                 direction: np.ndarray | None = None, vertex_confidence: np.ndarray | None = None,
                 distance_factor: float = 4.0, margin_px: int = 4) -> VirtualView:
    """Ray-cast a single-view mesh into a virtual pinhole camera looking along ``direction``.

    Parameters
    ----------
    vertices, triangles : arrays
        The scan as a mesh, in the file's frame.
    pixel_m : float
        Pixel footprint at the scan's centre (about the scan's own sample spacing).
    direction : (3,) array, optional
        From the surface towards the sensor; default :func:`view_direction`.
    vertex_confidence : (V,) array, optional
        The file's per-vertex confidence in [0, 1], interpolated into the confidence.
    distance_factor : float
        Camera distance from the scan's centre in units of its extent (larger: closer to orthographic).
    """
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64)
    if len(t) == 0:
        raise ScannerError("the scan has no surface to resample (no triangles, or too few points)")
    d = view_direction(v, t) if direction is None else np.asarray(direction, float) / np.linalg.norm(direction)
    r = _view_basis(d)
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
    extent = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    eye = centre + distance_factor * extent * d
    file_from_camera = frames.make_transform(r, eye)
    local = frames.apply(frames.invert(file_from_camera), v)
    if local[:, 2].min() <= 0:
        raise ScannerError("the scan wraps around its own view direction; it is not a single-view scan")
    f = distance_factor * extent / pixel_m
    xn, yn = local[:, 0] / local[:, 2], local[:, 1] / local[:, 2]
    x0, x1, y0, y1 = f * xn.min(), f * xn.max(), f * yn.min(), f * yn.max()
    width, height = int(np.ceil(x1 - x0)) + 2 * margin_px, int(np.ceil(y1 - y0)) + 2 * margin_px
    if width * height > 16_000_000:
        raise ScannerError(f"the scan would resample to {width}x{height} pixels; give a larger pixel size")
    k = np.array([[f, 0, margin_px - x0], [0, f, margin_px - y0], [0, 0, 1]])
    camera = CameraModel(width, height, k, np.zeros(5))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(local.astype(np.float32)), o3d.core.Tensor(t.astype(np.uint32)))
    rays = camera.pixel_rays().astype(np.float32)
    query = np.concatenate([np.zeros_like(rays), rays], axis=-1)
    hit = scene.cast_rays(o3d.core.Tensor(query))
    depth = hit["t_hit"].numpy()            # along the (x/z, y/z, 1) ray: its length in z is 1
    known = np.isfinite(depth)
    points = np.where(known[..., None], rays * np.where(known, depth, 0)[..., None], np.nan).astype(np.float32)
    normals, defined, incidence = grid_normals(points, known, max_jump_ratio=0.05)
    valid = known & defined
    confidence = incidence
    if vertex_confidence is not None:
        ids = np.where(valid, hit["primitive_ids"].numpy(), 0).astype(np.int64)
        uv = hit["primitive_uvs"].numpy()
        c = np.asarray(vertex_confidence, np.float64)[t[ids]]
        interp = (1 - uv.sum(-1)) * c[..., 0] + uv[..., 0] * c[..., 1] + uv[..., 1] * c[..., 2]
        confidence = confidence * np.clip(interp, 0, 1)
    confidence = np.where(valid, np.clip(confidence, 0, 1), 0).astype(np.float32)
    points[~valid] = np.nan
    normals[~valid] = 0
    scan = RangeScan(points, valid, confidence, normals.astype(np.float32), camera, file_from_camera.copy())
    return VirtualView(scan, file_from_camera, d)
