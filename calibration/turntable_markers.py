"""The turntable axis from ArUco markers fixed to the platform.

Many turntable scanners (e.g. the desktop-turntable data set: DICT_4X4_50, 30 mm markers at
+-90 mm) stick a few square markers on the platform instead of standing a board on it. Seen at
several turntable angles they give the axis as a board would:

1. **Detection** (:func:`detect_markers`): OpenCV's ``aruco.ArucoDetector``, then each corner
   where lines fitted to the marker's outer edges meet (:func:`refine_corners`: OpenCV's corner
   refinements shrink a marker by a fraction of a pixel); the four corners of each marker in
   OpenCV's order (the printed marker's top-left, top-right, bottom-right, bottom-left).
2. **Layout** (:func:`measure_layout`): where the markers lie on the platform is measured, not
   assumed (stuck on by hand, they are never exactly where a drawing puts them). Each marker's
   pose alone (``SOLVEPNP_IPPE_SQUARE``) in the view showing the most of them gives a first
   layout in the plane fitted to them; then a bundle adjustment over every view refines each
   marker's position and in-plane rotation (the platform is flat and each marker a square of the
   given size) together with the platform's pose in each view, minimising the corners'
   reprojection errors in pixels (``scipy.optimize.least_squares``, Huber loss of 1 px).
3. **Axis** (:func:`markers_axis`): the markers form one rigid planar "board" whose pose per view
   goes to :func:`calibration.turntable_axis.fit_turntable_axis` (the platform plane is the
   markers' plane: printed paper has no thickness worth modelling).

The layout frame follows the board convention of :mod:`calibration.frames`: z = 0 on the
printed surface, +z into the platform (down), origin at the markers' centroid.

**Scale.** A marker's printed size sets the metric of everything measured from the markers
(every translation scales with it about the camera centre). Printers rarely print at exactly
100%, so :func:`plane_scale` measures the factor that puts the markers' plane through points
known to lie on the platform, triangulated by another calibrated sensor (e.g. the laser line on
the platform, whose plane was calibrated on a checkerboard); the caller then measures again
with the corrected marker size (:class:`MarkerAxisResult` records both).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.optimize import least_squares

from calibration import frames
from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from calibration.turntable_axis import TurntableAxisResult, TurntableView, fit_turntable_axis

log = logging.getLogger(__name__)

#: A detection: marker id -> its (4, 2) corners in pixels, OpenCV's order.
MarkerDetection = Mapping[int, np.ndarray]


def marker_dictionary(name: str):
    """OpenCV's predefined ArUco dictionary ``name`` (e.g. ``"DICT_4X4_50"``)."""
    if not str(name).startswith("DICT_") or not hasattr(cv2.aruco, name):
        raise ScannerError(f"unknown ArUco dictionary {name!r}; use one of OpenCV's names, e.g. DICT_4X4_50")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def _side_line(gx: np.ndarray, gy: np.ndarray, a: np.ndarray, b: np.ndarray, *, samples: int,
               search_px: float) -> tuple[np.ndarray, float] | None:
    """``(normal, offset)`` of the line through the sub-pixel edge points along the side ``a``-``b``."""
    d = b - a
    length = float(np.linalg.norm(d))
    if length < 4.0:
        return None
    d /= length
    n = np.array([-d[1], d[0]])
    t = np.linspace(0.15, 0.85, samples) * length
    offsets = np.arange(-search_px, search_px + 1e-9, 0.25)
    q = a[None, None, :] + t[:, None, None] * d + offsets[None, :, None] * n          # (S, O, 2)
    mx = cv2.remap(gx, q[..., 0].astype(np.float32), q[..., 1].astype(np.float32), cv2.INTER_LINEAR)
    my = cv2.remap(gy, q[..., 0].astype(np.float32), q[..., 1].astype(np.float32), cv2.INTER_LINEAR)
    m = np.abs(mx * n[0] + my * n[1])
    k = np.argmax(m, axis=1)
    inner = (k > 0) & (k < len(offsets) - 1)
    rows = np.flatnonzero(inner)
    if len(rows) < 6:
        return None
    lo, mid, hi = m[rows, k[rows] - 1], m[rows, k[rows]], m[rows, k[rows] + 1]
    den = lo - 2 * mid + hi
    delta = np.where(den < 0, 0.5 * (lo - hi) / np.where(den < 0, den, -1.0), 0.0)
    pts = a + t[rows, None] * d + (offsets[k[rows]] + delta * 0.25)[:, None] * n
    for _ in range(2):                          # total least squares, then without the far points
        c = pts.mean(axis=0)
        normal = np.linalg.svd(pts - c)[2][1]
        far = np.abs((pts - c) @ normal) > 0.5
        if not far.any() or far.sum() > len(pts) // 2:
            break
        pts = pts[~far]
    return normal, float(normal @ c)


def refine_corners(grey: np.ndarray, corners: np.ndarray, *, samples: int = 24, search_px: float = 2.0) -> np.ndarray:
    """A marker's corners as the intersections of lines fitted to its four outer edges.

    Along each side, the strongest gradient across it within ``search_px`` (sub-pixel by a
    parabola) is an edge point; a line through them (total least squares) per side, and the
    corners where neighbouring lines meet. The edge of a blurred step is where its gradient
    peaks, whatever the blur, so these corners are unbiased, where OpenCV's corner refinements
    (``SUBPIX``, ``CONTOUR``, ``APRILTAG``) pull a marker's convex outer corners inwards: by
    0.35-0.5 px on the rendered markers of ``tests/calibration/test_turntable_markers.py``, which
    makes a 45-px marker look 1.5% smaller (and the platform 1.5% further away). A corner the
    fit moves further than ``search_px`` keeps OpenCV's position.
    """
    g = np.asarray(grey, np.float32)
    gx = cv2.Sobel(g, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(g, cv2.CV_32F, 0, 1, ksize=3)
    c = np.asarray(corners, np.float64).reshape(4, 2)
    lines = [_side_line(gx, gy, c[k], c[(k + 1) % 4], samples=samples, search_px=search_px) for k in range(4)]
    out = c.copy()
    for k in range(4):
        before, after = lines[(k - 1) % 4], lines[k]          # the sides that meet at corner k
        if before is None or after is None:
            continue
        m = np.array([before[0], after[0]])
        if abs(np.linalg.det(m)) < 0.1:
            continue
        p = np.linalg.solve(m, np.array([before[1], after[1]]))
        if np.linalg.norm(p - c[k]) <= search_px:
            out[k] = p
    return out


def detect_markers(image: np.ndarray, dictionary: str = "DICT_4X4_50") -> dict[int, np.ndarray]:
    """Markers of ``dictionary`` in a grey or colour (RGB/BGR) image: id -> (4, 2) float64 corners.

    OpenCV's detector finds them (sub-pixel corners), :func:`refine_corners` moves the corners onto
    the edges. A marker id seen twice (a reflection, a second print) is left out: which one belongs
    to the platform cannot be told.
    """
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    corners, ids, _ = cv2.aruco.ArucoDetector(marker_dictionary(dictionary), params).detectMarkers(grey)
    if ids is None:
        return {}
    ids = ids.ravel().astype(int)
    unique, counts = np.unique(ids, return_counts=True)
    twice = set(unique[counts > 1].tolist())
    if twice:
        log.warning("marker id(s) %s seen more than once; left out", sorted(twice))
    return {int(i): refine_corners(grey, c.reshape(4, 2)) for i, c in zip(ids, corners) if int(i) not in twice}


def _square(size_m: float) -> np.ndarray:
    """A marker's corners in its own frame (board convention: x right, y down, z into the print)."""
    h = size_m / 2.0
    return np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])


def marker_pose(corners: np.ndarray, size_m: float, camera: CameraModel) -> np.ndarray:
    """``camera_from_marker`` (board convention) of one marker from its four corners (IPPE)."""
    h = size_m / 2.0
    opencv_square = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])   # y up, z out
    ok, rv, tv = cv2.solvePnP(opencv_square, np.asarray(corners, np.float64), camera.K, camera.dist,
                              flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        raise ScannerError("a marker's pose could not be solved; check the camera calibration")
    return frames.make_transform(cv2.Rodrigues(rv)[0], tv.ravel()) @ np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass(frozen=True, eq=False)
class MarkerLayout:
    """Where the markers lie on the platform.

    Attributes
    ----------
    size_m : float
        The markers' side (outer edge of the black border).
    centres : dict
        Marker id -> (x, y) of its centre in the layout frame (metres).
    angles_rad : dict
        Marker id -> its rotation about the layout's z axis.
    """

    size_m: float
    centres: dict[int, np.ndarray]
    angles_rad: dict[int, float]

    @property
    def ids(self) -> list[int]:
        return sorted(self.centres)

    def corners(self, marker_id: int) -> np.ndarray:
        """(4, 3) corners of a marker in the layout frame, in OpenCV's corner order."""
        c, s = np.cos(self.angles_rad[marker_id]), np.sin(self.angles_rad[marker_id])
        r = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return _square(self.size_m) @ r.T + np.r_[self.centres[marker_id], 0.0]

    def points(self, detection: MarkerDetection) -> tuple[np.ndarray, np.ndarray]:
        """``(object points (N, 3), image points (N, 2))`` of the layout's markers in ``detection``."""
        ids = [i for i in self.ids if i in detection]
        if not ids:
            return np.zeros((0, 3)), np.zeros((0, 2))
        return np.vstack([self.corners(i) for i in ids]), np.vstack([detection[i] for i in ids])

    def scaled(self, factor: float) -> MarkerLayout:
        """The same layout with every length times ``factor`` (markers printed at another scale)."""
        return MarkerLayout(self.size_m * factor, {i: c * factor for i, c in self.centres.items()},
                            dict(self.angles_rad))

    @classmethod
    def from_description(cls, size_mm: float, description: Mapping[str, Mapping]) -> MarkerLayout:
        """The layout :meth:`describe` wrote (with the markers' side in mm), as a rig calibration keeps it."""
        return cls(float(size_mm) / 1000.0,
                   {int(i): np.asarray(d["centre_mm"], float) / 1000.0 for i, d in description.items()},
                   {int(i): float(np.deg2rad(d["angle_deg"])) for i, d in description.items()})

    def describe(self) -> dict:
        """JSON-ready: per marker id, its centre in mm and its rotation in degrees."""
        return {str(i): {"centre_mm": [round(float(v) * 1000, 2) for v in self.centres[i]],
                         "angle_deg": round(float(np.rad2deg(self.angles_rad[i])), 2)} for i in self.ids}


def layout_pose(detection: MarkerDetection, layout: MarkerLayout, camera: CameraModel
                ) -> tuple[np.ndarray, float] | None:
    """``(camera_from_layout, reprojection RMS px)`` from the markers seen, or None if fewer than two."""
    obj, img = layout.points(detection)
    if len(obj) < 8:
        return None
    ok, rv, tv = cv2.solvePnP(obj, img, camera.K, camera.dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        return None
    rv, tv = cv2.solvePnPRefineLM(obj, img, camera.K, camera.dist, rv, tv)
    proj, _ = cv2.projectPoints(obj, rv, tv, camera.K, camera.dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))
    return frames.make_transform(cv2.Rodrigues(rv)[0], tv.ravel()), rms


def _initial_layout(detection: MarkerDetection, size_m: float, camera: CameraModel) -> MarkerLayout:
    poses = {i: marker_pose(c, size_m, camera) for i, c in detection.items()}
    centres = np.array([poses[i][:3, 3] for i in sorted(poses)])
    origin = centres.mean(axis=0)
    z = np.mean([poses[i][:3, 2] for i in poses], axis=0)
    z /= np.linalg.norm(z)
    x = poses[min(poses)][:3, 0] - (poses[min(poses)][:3, 0] @ z) * z
    x /= np.linalg.norm(x)
    layout_from_camera = frames.invert(frames.make_transform(np.stack([x, np.cross(z, x), z], axis=1), origin))
    out_c, out_a = {}, {}
    for i, t in poses.items():
        local = layout_from_camera @ t
        out_c[i] = local[:2, 3].copy()
        out_a[i] = float(np.arctan2(local[1, 0], local[0, 0]))
    return MarkerLayout(size_m, out_c, out_a)


def measure_layout(detections: Sequence[MarkerDetection], camera: CameraModel, *, size_m: float,
                   min_markers: int = 3) -> tuple[MarkerLayout, list[np.ndarray | None], list[float | None]]:
    """Measure the markers' layout on the platform from several views of it (bundle adjustment).

    Parameters
    ----------
    detections : sequence of id -> corners
        One per view (e.g. the platform at several turntable angles).
    camera : CameraModel
    size_m : float
        The markers' side.
    min_markers : int
        Fewest markers the whole set must show.

    Returns
    -------
    layout : MarkerLayout
        Origin at the markers' centroid, x along the first id's marker.
    poses : list
        ``camera_from_layout`` per view (None where fewer than two markers are seen).
    rms_px : list
        Reprojection RMS per view (None likewise).
    """
    detections = [dict(d) for d in detections]
    seen = sorted({i for d in detections for i in d})
    if len(seen) < min_markers:
        raise ScannerError(f"only {len(seen)} platform marker(s) found (ids {seen}); need {min_markers} or more: "
                           f"check the marker dictionary and that the markers are in view")
    ref = max(range(len(detections)), key=lambda k: len(detections[k]))
    layout = _initial_layout(detections[ref], size_m, camera)
    for i in seen:                      # markers the reference view misses: from the first view showing them
        if i not in layout.centres:
            k = next(k for k, d in enumerate(detections) if i in d and layout_pose(d, layout, camera) is not None)
            t = layout_pose(detections[k], layout, camera)[0]
            local = frames.invert(t) @ marker_pose(detections[k][i], size_m, camera)
            layout.centres[i] = local[:2, 3].copy()
            layout.angles_rad[i] = float(np.arctan2(local[1, 0], local[0, 0]))
    views = [k for k, d in enumerate(detections) if layout_pose(d, layout, camera) is not None]
    if not views:
        raise ScannerError("no view shows two platform markers together; the platform's pose cannot be found")
    init = [layout_pose(detections[k], layout, camera)[0] for k in views]
    ids = layout.ids
    anchor = ids[0]

    def unpack(p):
        free = [i for i in ids if i != anchor]
        m = p[:3 * len(free)].reshape(-1, 3)
        centres = {anchor: layout.centres[anchor]} | {i: m[j, :2] for j, i in enumerate(free)}
        angles = {anchor: layout.angles_rad[anchor]} | {i: float(m[j, 2]) for j, i in enumerate(free)}
        return MarkerLayout(size_m, centres, angles), p[3 * len(free):].reshape(-1, 6)

    def residuals(p):
        lay, poses = unpack(p)
        out = []
        for k, pose in zip(views, poses):
            obj, img = lay.points(detections[k])
            proj, _ = cv2.projectPoints(obj, pose[:3], pose[3:], camera.K, camera.dist)
            out.append((proj.reshape(-1, 2) - img).ravel())
        return np.concatenate(out)

    p0 = [np.r_[layout.centres[i], layout.angles_rad[i]] for i in ids if i != anchor]
    p0 += [np.r_[cv2.Rodrigues(t[:3, :3])[0].ravel(), t[:3, 3]] for t in init]
    fit = least_squares(residuals, np.concatenate(p0), loss="huber", f_scale=1.0, x_scale="jac")
    layout, _ = unpack(fit.x)
    # Re-centre on the markers' centroid (a gauge), then the views' poses in that frame.
    shift = np.mean([layout.centres[i] for i in ids], axis=0)
    layout = MarkerLayout(size_m, {i: layout.centres[i] - shift for i in ids}, layout.angles_rad)
    poses: list[np.ndarray | None] = [None] * len(detections)
    rms: list[float | None] = [None] * len(detections)
    for k in views:
        t, e = layout_pose(detections[k], layout, camera)
        poses[k], rms[k] = t, e
    return layout, poses, rms


@dataclass(eq=False)
class MarkerAxisResult:
    """The turntable axis found from platform markers.

    Attributes
    ----------
    axis : TurntableAxisResult
    layout : MarkerLayout
    view_rms_px : dict
        View name -> reprojection RMS of the markers with the measured layout.
    nominal_size_m : float
        The size the markers were said to have; ``layout.size_m`` is the one used.
    scale_source : str
        How ``layout.size_m`` was decided (``"nominal"`` or what measured it).
    """

    axis: TurntableAxisResult
    layout: MarkerLayout
    view_rms_px: dict[str, float]
    nominal_size_m: float
    scale_source: str = "nominal"
    extra: dict = field(default_factory=dict)

    @property
    def sense(self) -> float:
        """+1 if the reported angles turned counter-clockwise seen from above, -1 if clockwise."""
        return -1.0 if self.extra.get("sense") == "clockwise" else 1.0

    def quality(self) -> dict:
        """JSON-ready (``quality["turntable"]`` of a rig calibration)."""
        return {**self.axis.quality(), "method": "platform markers",
                "marker_size_mm": round(self.layout.size_m * 1000, 3),
                "nominal_marker_size_mm": round(self.nominal_size_m * 1000, 3), "marker_scale": self.scale_source,
                "view_rms_px": {k: round(v, 3) for k, v in self.view_rms_px.items()},
                "layout": self.layout.describe(), **self.extra}


def turn_sense(poses: Sequence[np.ndarray], angles_deg: Sequence[float], up: np.ndarray) -> float:
    """+1 if the reported ``angles_deg`` turn the platform counter-clockwise seen from above, else -1.

    Decided on the view whose reported turn from the first is nearest a quarter turn (a half
    turn has no sense), from the rotation of the platform's pose about ``up`` (camera frame).
    """
    turns = (np.asarray(angles_deg, float) - angles_deg[0] + 180.0) % 360.0 - 180.0
    k = int(np.argmin(np.abs(np.abs(turns) - 90.0)))
    if abs(turns[k]) < 5.0:
        raise ScannerError("the platform views do not turn the platform; capture it at several angles")
    w = cv2.Rodrigues(poses[k][:3, :3] @ poses[0][:3, :3].T)[0].ravel()
    measured = float(np.rad2deg(w @ up))
    return 1.0 if measured * turns[k] > 0 else -1.0


def markers_axis(views: Sequence[tuple[str, float, MarkerDetection]], camera: CameraModel, *, size_m: float,
                 platform: MarkerDetection | None = None, camera_x_axis=(1.0, 0.0, 0.0),
                 sense: float | None = None) -> MarkerAxisResult:
    """The turntable axis from platform markers seen at several reported angles.

    Parameters
    ----------
    views : sequence of (name, reported angle in degrees, detection)
        At least three angles (see :func:`calibration.turntable_axis.fit_turntable_axis`).
    camera : CameraModel
    size_m : float
        The markers' side.
    platform : detection, optional
        A view of the platform for its plane (default: the first view).
    camera_x_axis : (3,) array
        Passed on to :func:`~calibration.turntable_axis.fit_turntable_axis` (the base frame's gauge).
    sense : {1, -1} or None
        -1: the reported angles grow clockwise seen from above (they are negated, and
        ``extra["sense"]`` says so); None: decided from the views (:func:`turn_sense`).
    """
    views = list(views)
    extra = [] if platform is None else [platform]
    layout, poses, rms = measure_layout([d for _, _, d in views] + extra, camera, size_m=size_m)
    kept = [k for k in range(len(views)) if poses[k] is not None]
    left_out = [views[k][0] for k in range(len(views)) if poses[k] is None]
    if left_out:
        log.warning("platform markers: too few markers seen in %s; left out", ", ".join(left_out))
    flat = poses[-1] if platform is not None else poses[kept[0]] if kept else None
    if flat is None or len(kept) < 3:
        raise ScannerError("the platform markers are seen together in fewer than 3 views or not in the platform "
                           "view; the turntable axis cannot be found")
    if sense is None:
        sense = turn_sense([poses[k] for k in kept], [views[k][1] for k in kept], -flat[:3, 2])
    used = [TurntableView(views[k][0], sense * float(views[k][1]), poses[k], layout.points(views[k][2])[0])
            for k in kept]
    axis = fit_turntable_axis(used, platform_camera_from_board=flat, board_thickness_m=0.0,
                              camera_x_axis=camera_x_axis)
    names = [name for name, _, _ in views] + (["platform"] if platform is not None else [])
    return MarkerAxisResult(axis, layout, {n: r for n, r in zip(names, rms) if r is not None}, size_m,
                            extra={"sense": "counter-clockwise" if sense > 0 else "clockwise"})


def plane_scale(camera_from_base: np.ndarray, points: np.ndarray) -> float:
    """The factor that moves the platform plane of ``camera_from_base`` through ``points``.

    Every length measured from the markers scales about the camera centre with their printed
    size: the platform plane ``n . x = d`` becomes ``n . x = s d``. ``points`` (N, 3),
    camera frame, lie on the platform as another calibrated sensor measured them; ``s`` is the
    median of ``n . p / d`` (robust to the few that are not on it).
    """
    p = np.asarray(points, float).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 10:
        raise ScannerError(f"only {len(p)} points on the platform to measure the markers' scale; need 10 or more")
    n = camera_from_base[:3, 2]
    d = float(n @ camera_from_base[:3, 3])
    return float(np.median(p @ n) / d)


def corners_in_turntable(detection: MarkerDetection, layout: MarkerLayout, camera: CameraModel,
                         camera_from_base: np.ndarray, angle_deg: float, *, min_markers: int = 2
                         ) -> dict[int, np.ndarray]:
    """The markers seen in one view, their corners (4, 3) in the turntable frame (empty if fewer than
    ``min_markers``: two small squares leave the platform's tilt about the line between them loose).

    The view's platform pose comes from the markers alone; the turntable frame from
    ``camera_from_base`` and the view's reported ``angle_deg``. If the axis and the angles are
    right, every view gives the same corners.
    """
    if sum(i in detection for i in layout.ids) < max(2, min_markers):
        return {}
    found = layout_pose(detection, layout, camera)
    if found is None:
        return {}
    tt_from_layout = frames.rotation_z(-angle_deg) @ frames.invert(camera_from_base) @ found[0]
    return {i: frames.apply(tt_from_layout, layout.corners(i)) for i in layout.ids if i in detection}


def corner_agreement(corners: Sequence[Mapping[int, np.ndarray]], pairs: Sequence[tuple[int, int]]) -> dict:
    """Distances (mm) between the same markers' corners in pairs of views (see :func:`corners_in_turntable`).

    Returns ``{"pairs", "corners", "median_mm", "p90_mm", "radial_mad_mm", "tangential_mad_mm",
    "vertical_mad_mm"}`` (None values when no pair shares a marker); the components split the
    differences along the axis (vertical: a tilted axis), away from it (radial) and around it
    (tangential: wrong angles, growing with the radius). An axis in the wrong place moves all the
    corners of a pair half a turn apart by one vector, twice its offset.
    """
    d, parts, used = [], [], 0
    for i, j in pairs:
        shared = sorted(set(corners[i]) & set(corners[j]))
        if not shared:
            continue
        used += 1
        a = np.vstack([corners[i][m] for m in shared])
        b = np.vstack([corners[j][m] for m in shared])
        diff, mid = b - a, (a + b) / 2
        radial = mid[:, :2] / np.linalg.norm(mid[:, :2], axis=1, keepdims=True)
        tangential = np.column_stack([-radial[:, 1], radial[:, 0]])
        d.append(np.linalg.norm(diff, axis=1))
        parts.append(np.column_stack([np.einsum("ij,ij->i", diff[:, :2], radial),
                                      np.einsum("ij,ij->i", diff[:, :2], tangential), diff[:, 2]]))
    if not d:
        return {"pairs": 0, "corners": 0, "median_mm": None, "p90_mm": None, "radial_mad_mm": None,
                "tangential_mad_mm": None, "vertical_mad_mm": None}
    dist, comp = np.concatenate(d) * 1000, np.vstack(parts) * 1000
    mad = np.median(np.abs(comp - np.median(comp, axis=0)), axis=0)
    return {"pairs": used, "corners": len(dist), "median_mm": round(float(np.median(dist)), 4),
            "p90_mm": round(float(np.percentile(dist, 90)), 4), "radial_mad_mm": round(float(mad[0]), 4),
            "tangential_mad_mm": round(float(mad[1]), 4), "vertical_mad_mm": round(float(mad[2]), 4)}
