"""Accumulating laser stripes over a turntable revolution into organised range scans.

Each *station* (a turntable angle) gives one stripe per laser: a few hundred
points on the laser plane, moved into the turntable frame with the station's
reported angle (``turntable_from_camera``). A single stripe is a one-pixel-wide
curve, which the projective TSDF fusion of :mod:`scanner.fusion.tsdf` and the grid
normals cannot use well, so consecutive stations are grouped into ``sectors``:

1. the points of every station in a sector (both lasers) are expressed in the
   camera frame at the sector's central angle and projected into the camera;
2. **visibility**: a z-buffer on cells of ``cell_px`` pixels keeps the points
   within ``depth_tolerance_m`` of the nearest one in their cell (a surface
   seen by a neighbouring station can be hidden at the central angle);
3. the kept points are triangulated (Delaunay) in undistorted normalised image
   coordinates ``(x/z, y/z)``, triangles with a 3D edge longer than
   ``max_edge_factor`` x the median edge (gaps, depth steps) are dropped, and
   every pixel centre inside a triangle (rasterised, vectorised, per triangle's
   bounding box) gets the barycentric interpolation of
   the corners' inverse depths (exact for a planar facet, since ``1/z`` is
   affine in ``(x/z, y/z)`` on a plane) and of their stripe confidences;
4. normals from the grid (:func:`scanner.geometry.grid_normals.grid_normals`); the
   confidence is the stripe confidence times the incidence on the camera ray.

The result is one :class:`~scanner.geometry.range_scan.RangeScan` per sector, posed at
the central angle, which :func:`scanner.merge.register_and_fuse.fuse` (and the pose
refinement) take unchanged. Sixteen sectors of 22.5 degrees keep the points of
a sector visible from its central view and give the fusion 16 viewpoints, as a
16-view structured-light scan.

With one laser a sector is a strip of the surface only as wide as its turn, and neighbouring
strips meet edge to edge, where the fusion leaves slits; ``overlap`` makes each sector take its
neighbours' stations too (``overlap=1``: every station in three sectors, as the importer of the
desktop-turntable capture sets it), so that every part of the surface is in two or three range
scans. A face nearly parallel to the laser sheet is swept in a few steps, its stripes millimetres
apart: ``max_edge_factor`` says how far apart stripes may be interpolated across.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import Delaunay, QhullError

from calibration import frames
from calibration.camera_model import CameraModel
from calibration.rig_calibration import LaserPlane
from scanner.decoding.laser_stripe import Stripe, StripeOptions
from scanner.geometry.grid_normals import grid_normals
from scanner.geometry.laser_triangulation import plane_depth_map, triangulate_pixels
from scanner.geometry.range_scan import RangeScan
from scanner.geometry.turntable_pose import turntable_from_camera
from scanner.geometry.working_volume import WorkingVolume

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class LaserScanOptions:
    """Options of the laser-scan accumulation.

    Attributes
    ----------
    sectors : int
        Range scans per revolution.
    stripe : StripeOptions
    min_angle_deg : float
        Stripe pixels whose ray meets the laser plane at less than this are dropped.
    volume_margin_m : float
        The stripe search is restricted to pixels whose plane point lies within
        the working volume grown by this margin.
    cell_px : int
        Cell size of the visibility z-buffer.
    depth_tolerance_m : float
        Points this much behind the nearest in their cell are still visible.
    max_edge_factor : float
        Interpolating triangles with an edge longer than this times the median edge are dropped.
    overlap : float
        Each sector also takes the stations this fraction of a sector's width beyond either of its
        edges (0: sectors do not overlap; 0.5: each station is in two sectors). With one laser a
        sector is a strip of the surface as wide as its turn; overlapping strips let the fusion
        and the registration see every part of the surface twice.
    """

    sectors: int = 16
    stripe: StripeOptions = field(default_factory=StripeOptions)
    min_angle_deg: float = 5.0
    volume_margin_m: float = 0.005
    cell_px: int = 3
    depth_tolerance_m: float = 0.004
    max_edge_factor: float = 3.0
    overlap: float = 0.0

    def __post_init__(self) -> None:
        if not 1 <= self.sectors <= 360:
            raise ValueError(f"sectors must be in 1..360, got {self.sectors}")
        if not 0.0 <= self.overlap <= 2.0:
            raise ValueError(f"overlap must be in 0..2 (sector widths), got {self.overlap}")


def allowed_pixels(camera: CameraModel, plane: LaserPlane, camera_from_base: np.ndarray,
                   volume: WorkingVolume, *, margin_m: float = 0.005) -> np.ndarray:
    """(H, W) bool: pixels whose ray meets ``plane`` inside the working volume (grown by ``margin_m``).

    The volume is a cylinder about the turntable axis, so the mask does not depend on the angle.
    """
    pts = plane_depth_map(camera, plane)
    tt = frames.apply(frames.invert(camera_from_base), np.nan_to_num(pts, nan=1e6))
    grown = WorkingVolume(radius_m=volume.radius_m + margin_m, height_m=volume.height_m + margin_m,
                          platform_margin_m=volume.platform_margin_m - margin_m)
    return np.isfinite(pts[..., 0]) & grown.contains(tt)


@dataclass(eq=False)
class StationPoints:
    """The triangulated stripe points of one station, in the turntable frame."""

    angle_deg: float
    points: np.ndarray       # (N, 3) turntable frame
    confidence: np.ndarray   # (N,)
    laser: np.ndarray        # (N,) laser index


def station_points(camera: CameraModel, planes: list[LaserPlane], stripes: list[Stripe | None],
                   camera_from_base: np.ndarray, angle_deg: float, volume: WorkingVolume, *,
                   min_angle_deg: float = 5.0) -> StationPoints:
    """Triangulate one station's stripes (one per laser, None for a laser not captured)."""
    tt_from_cam = turntable_from_camera(camera_from_base, angle_deg)
    pts, conf, which = [], [], []
    for i, (plane, stripe) in enumerate(zip(planes, stripes)):
        if stripe is None or stripe.count == 0:
            continue
        xy, c = stripe.pixels()
        p, _ = triangulate_pixels(camera, xy, plane, min_angle_deg=min_angle_deg)
        ok = np.isfinite(p[:, 0])
        p_tt = frames.apply(tt_from_cam, p[ok])
        inside = volume.contains(p_tt)
        pts.append(p_tt[inside])
        conf.append(c[ok][inside])
        which.append(np.full(int(inside.sum()), i))
    if not pts:
        return StationPoints(float(angle_deg), np.zeros((0, 3)), np.zeros(0, np.float32), np.zeros(0, int))
    return StationPoints(float(angle_deg), np.concatenate(pts), np.concatenate(conf), np.concatenate(which))


def sector_of(angle_deg: float, sectors: int) -> int:
    """Index of the sector (of ``sectors`` equal ones starting at 0 deg) holding ``angle_deg``."""
    return int(np.floor((angle_deg % 360.0) / (360.0 / sectors))) % sectors


def sectors_of(angle_deg: float, sectors: int, overlap: float = 0.0) -> list[int]:
    """The sectors that take a station at ``angle_deg``, its own first.

    Sector ``j`` covers ``[j, j + 1)`` sector widths from 0 deg, grown by ``overlap`` widths on
    either side (``[j - overlap, j + 1 + overlap)``), so a station is in ``1 + 2 * overlap``
    sectors (rounded down or up by where it lies).
    """
    own = sector_of(angle_deg, sectors)
    if overlap <= 0 or sectors == 1:
        return [own]
    x = (angle_deg % 360.0) / (360.0 / sectors)
    rel = (x - np.arange(sectors) + sectors / 2.0) % sectors - sectors / 2.0     # from each sector's start
    return [own] + [j for j in np.flatnonzero((rel >= -overlap) & (rel < 1.0 + overlap)).tolist() if j != own]


def _circular_mean_deg(angles: np.ndarray) -> float:
    a = np.deg2rad(angles)
    return float(np.rad2deg(np.arctan2(np.sin(a).mean(), np.cos(a).mean())))


def _visible(pix: np.ndarray, z: np.ndarray, cell_px: int, tol_m: float) -> np.ndarray:
    """Points within ``tol_m`` of the nearest point in their ``cell_px`` image cell."""
    cells = np.floor(pix / cell_px).astype(np.int64)
    key = cells[:, 1] * 1_000_003 + cells[:, 0]
    _, inverse = np.unique(key, return_inverse=True)
    zmin = np.full(inverse.max() + 1, np.inf)
    np.minimum.at(zmin, inverse, z)
    return z <= zmin[inverse] + tol_m


def sector_scan(camera: CameraModel, points_tt: np.ndarray, confidence: np.ndarray,
                camera_from_base: np.ndarray, angle_deg: float, *,
                options: LaserScanOptions = LaserScanOptions()) -> RangeScan:
    """An organised range scan, seen from ``angle_deg``, of turntable-frame laser points."""
    h, w = camera.shape
    tt_from_cam = turntable_from_camera(camera_from_base, angle_deg)
    empty = RangeScan(np.full((h, w, 3), np.nan, np.float32), np.zeros((h, w), bool), np.zeros((h, w), np.float32),
                      np.zeros((h, w, 3), np.float32), camera, tt_from_cam, float(angle_deg))
    if len(points_tt) < 3:
        return empty
    p = frames.apply(frames.invert(tt_from_cam), points_tt)
    front = p[:, 2] > 1e-3
    p, conf = p[front], np.asarray(confidence, np.float64)[front]
    pix, _ = camera.project(p)
    inside = np.isfinite(pix[:, 0]) & (pix[:, 0] > -1) & (pix[:, 0] < w) & (pix[:, 1] > -1) & (pix[:, 1] < h)
    p, conf, pix = p[inside], conf[inside], pix[inside]
    keep = _visible(pix, p[:, 2], options.cell_px, options.depth_tolerance_m)
    p, conf = p[keep], conf[keep]
    if len(p) < 3:
        return empty
    uv = p[:, :2] / p[:, 2:3]
    try:
        tri = Delaunay(uv)
    except QhullError:  # degenerate (collinear) point sets: nothing to interpolate
        return empty
    simp = tri.simplices
    e = np.stack([np.linalg.norm(p[simp[:, a]] - p[simp[:, b]], axis=1) for a, b in ((0, 1), (1, 2), (2, 0))], 1)
    longest = e.max(axis=1)
    good = longest <= options.max_edge_factor * np.median(e)
    yy, xx, tri_of, bary = _rasterize(simp[good], pix[keep], uv, camera.pixel_rays())
    corners = simp[good][tri_of]
    inv_z = (bary * (1.0 / p[corners, 2])).sum(axis=1)
    c = (bary * conf[corners]).sum(axis=1)
    points = np.full((h, w, 3), np.nan, np.float32)
    valid = np.zeros((h, w), bool)
    conf_img = np.zeros((h, w), np.float32)
    ok = inv_z > 0
    yy, xx, inv_z, c = yy[ok], xx[ok], inv_z[ok], c[ok]
    points[yy, xx] = camera.pixel_rays()[yy, xx] / inv_z[:, None].astype(np.float32)
    valid[yy, xx] = True
    conf_img[yy, xx] = c
    normals, defined, incidence = grid_normals(points, valid)
    valid &= defined
    conf_img = np.where(valid, np.clip(conf_img * incidence, 0, 1), 0).astype(np.float32)
    points[~valid] = np.nan
    normals[~valid] = 0
    return RangeScan(points, valid, conf_img, normals.astype(np.float32), camera, tt_from_cam, float(angle_deg))


def _rasterize(triangles: np.ndarray, pix: np.ndarray, uv: np.ndarray, rays: np.ndarray):
    """Pixel centres inside each triangle, and their barycentric coordinates.

    Candidates are the pixels of each triangle's bounding box in the (distorted)
    image; the inside test and the barycentric coordinates use the undistorted
    normalised coordinates ``uv`` of the corners and ``rays[..., :2]`` of the pixels.

    Returns rows, columns, the triangle index (into ``triangles``) and (N, 3) barycentrics.
    """
    h, w = rays.shape[:2]
    tp = pix[triangles]                                   # (T, 3, 2)
    x0 = np.clip(np.ceil(tp[..., 0].min(axis=1) - 0.5), 0, w - 1).astype(np.int64)
    x1 = np.clip(np.floor(tp[..., 0].max(axis=1) + 0.5), 0, w - 1).astype(np.int64)
    y0 = np.clip(np.ceil(tp[..., 1].min(axis=1) - 0.5), 0, h - 1).astype(np.int64)
    y1 = np.clip(np.floor(tp[..., 1].max(axis=1) + 0.5), 0, h - 1).astype(np.int64)
    bw, bh = x1 - x0 + 1, y1 - y0 + 1
    count = bw * bh
    tri_of = np.repeat(np.arange(len(triangles)), count)
    local = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    cols = x0[tri_of] + local % bw[tri_of]
    rows = y0[tri_of] + local // bw[tri_of]
    q = rays[rows, cols, :2].astype(np.float64)
    a, b, c = (uv[triangles[:, k]] for k in range(3))
    # Barycentrics: q = a + l1 (b - a) + l2 (c - a).
    e1, e2 = b - a, c - a
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    d = q - a[tri_of]
    with np.errstate(divide="ignore", invalid="ignore"):
        l1 = (d[:, 0] * e2[tri_of, 1] - d[:, 1] * e2[tri_of, 0]) / det[tri_of]
        l2 = (e1[tri_of, 0] * d[:, 1] - e1[tri_of, 1] * d[:, 0]) / det[tri_of]
    l0 = 1.0 - l1 - l2
    eps = -1e-9
    inside = (l0 >= eps) & (l1 >= eps) & (l2 >= eps)
    return rows[inside], cols[inside], tri_of[inside], np.column_stack([l0, l1, l2])[inside]


def accumulate_sectors(camera: CameraModel, stations: list[StationPoints], camera_from_base: np.ndarray, *,
                       options: LaserScanOptions = LaserScanOptions()):
    """Group stations into ``options.sectors`` sectors and yield one range scan per non-empty sector."""
    groups: dict[int, list[StationPoints]] = {}
    for st in stations:
        for k in sectors_of(st.angle_deg, options.sectors, options.overlap):
            groups.setdefault(k, []).append(st)
    for k in sorted(groups):
        group = groups[k]
        angle = _circular_mean_deg(np.array([st.angle_deg for st in group]))
        pts = np.concatenate([st.points for st in group])
        conf = np.concatenate([st.confidence for st in group])
        scan = sector_scan(camera, pts, conf, camera_from_base, angle, options=options)
        log.debug("sector %d at %.2f deg: %d stations, %d points -> %d pixels", k, angle, len(group), len(pts),
                  scan.count)
        yield scan
