"""The turntable's axis and platform in the camera frame, from board poses at several angles.

A board fixed to the platform is seen by the calibrated camera at several turntable angles;
each view gives ``camera_from_board`` (e.g. ``cv2.solvePnP`` on the detection, see
:func:`board_pose`). Between two views the board turned about the axis, so:

1. **Direction.** Every relative rotation ``R_i R_0^T`` has the axis as its fixed vector: the
   direction is the null vector (smallest right singular vector) of the stacked
   ``R_i R_j^T - I`` over all pairs (pairs with larger angles weigh more, as they should). Its
   sign is chosen so that the turntable's reported angles turn right-handed about it (+z up).
2. **Angles.** Each view's angle about that direction relative to the first, compared with
   the reported angles (their differences, as the zero is a gauge); measured in (-180, 180]
   deg, each is unwrapped by whole turns to its reported angle, so views may span a whole
   revolution, and the direction's sign is the one whose turns follow the reported ones.
3. **Point.** Every board corner moves on a circle about the axis: ``(I - R(phi_i)) c = q_i -
   R(phi_i) q_0`` for each corner, solved by linear least squares for the axis point ``c``
   (minimum norm along the axis); then a joint non-linear least-squares refinement of the
   direction, the point and the angles (``scipy.optimize.least_squares``) minimises the
   distances of the corners from their mean position in the turntable frame, in metres, and
   those distances are the residuals reported in mm.
4. **Platform.** The board lying flat on the platform gives its plane (the printed face, z = 0
   of the board) moved down by the board's thickness; the base origin is where the axis meets
   it.

``camera_from_base`` follows :mod:`calibration.rig_calibration`: z along the axis (up), origin on
the axis at the platform surface; the rotation about z (a gauge) is fixed so that the base x
axis is the camera's x axis projected onto the platform plane (the camera then looks along
about +y), at the turntable's reported zero.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.optimize import least_squares

from calibration import frames
from calibration.boards import BoardDetection
from calibration.camera_model import CameraModel
from calibration.errors import ScannerError


@dataclass(frozen=True, eq=False)
class TurntableView:
    """The board on the platform at one turntable angle.

    Attributes
    ----------
    name : str
    angle_deg : float
        The turntable's reported angle.
    camera_from_board : (4, 4) array
    object_points : (N, 3) array
        Board-frame corners seen in this view (their residuals are reported).
    """

    name: str
    angle_deg: float
    camera_from_board: np.ndarray
    object_points: np.ndarray


@dataclass(eq=False)
class TurntableAxisResult:
    """The fitted axis, platform and their quality.

    Attributes
    ----------
    direction : (3,) array
        Unit axis direction (up) in the camera frame.
    point : (3,) array
        The axis point on the platform surface (camera frame, metres).
    camera_from_base : (4, 4) array
    fitted_angles_deg : dict
        View name -> fitted angle relative to the first view.
    reported_angles_deg : dict
        View name -> reported angle relative to the first view.
    residual_rms_mm, residual_max_mm : float
        Corner distances from their mean turntable-frame position.
    platform_normal_angle_deg : float or None
        Angle between the axis and the platform plane's normal (a tilted platform or axis).
    """

    direction: np.ndarray
    point: np.ndarray
    camera_from_base: np.ndarray
    fitted_angles_deg: dict[str, float]
    reported_angles_deg: dict[str, float]
    residual_rms_mm: float
    residual_max_mm: float
    platform_normal_angle_deg: float | None

    def quality(self) -> dict:
        """JSON-ready figures (``quality["turntable"]`` of a rig calibration)."""
        diffs = [self.fitted_angles_deg[k] - self.reported_angles_deg[k] for k in self.fitted_angles_deg]
        return {"residual_rms_mm": round(self.residual_rms_mm, 5), "residual_max_mm": round(self.residual_max_mm, 5),
                "views_used": len(self.fitted_angles_deg),
                "fitted_angles_deg": {k: round(v, 4) for k, v in self.fitted_angles_deg.items()},
                "reported_angles_deg": {k: round(v, 4) for k, v in self.reported_angles_deg.items()},
                "angle_error_rms_deg": float(np.sqrt(np.mean(np.square(diffs)))) if diffs else None,
                "platform_normal_angle_deg": self.platform_normal_angle_deg}


def pairs_apart(angles_deg: Sequence[float], separation_deg: float) -> list[tuple[int, int]]:
    """Index pairs ``(i, j)``, ``i < j``, of views ``separation_deg`` apart (either way round the turn),
    within half the views' mean spacing (``360 / len(angles_deg)``); e.g. 180 for views half a turn apart."""
    a = np.asarray(angles_deg, float)
    if len(a) < 2:
        return []
    tolerance = 0.5 * 360.0 / len(a) + 1e-9
    sep = np.abs((a[None, :] - a[:, None] + 180.0) % 360.0 - 180.0)      # 0..180
    target = abs((float(separation_deg) + 180.0) % 360.0 - 180.0)
    i, j = np.nonzero(np.triu(np.abs(sep - target) <= tolerance, k=1))
    return list(zip(i.tolist(), j.tolist()))


def board_pose(detection: BoardDetection, camera: CameraModel) -> np.ndarray:
    """``camera_from_board`` of a detection (``cv2.solvePnP``, iterative, on all corners)."""
    if len(detection) < 4:
        raise ScannerError(f"a board pose needs at least 4 corners, got {len(detection)}; "
                           f"show more of the board")
    ok, rv, tv = cv2.solvePnP(detection.object_points.astype(np.float64),
                              detection.image_points.astype(np.float64).reshape(-1, 1, 2),
                              camera.K, camera.dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise ScannerError("the board's pose could not be solved; check the board spec and the camera calibration")
    return frames.make_transform(cv2.Rodrigues(rv)[0], tv.ravel())


def _rot(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    return frames.rotation_about_axis(axis, angle_rad)


def _signed_angle(r: np.ndarray, axis: np.ndarray) -> float:
    """Angle (rad) of rotation ``r`` about ``axis`` (its component about it)."""
    w = cv2.Rodrigues(np.asarray(r, dtype=np.float64))[0].ravel()
    return float(w @ axis)


def _unwrap_to(angles_rad: np.ndarray, reference_rad: np.ndarray) -> np.ndarray:
    """``angles_rad`` shifted by whole turns to lie within half a turn of ``reference_rad``."""
    return angles_rad + 2 * np.pi * np.round((reference_rad - angles_rad) / (2 * np.pi))


def _direction(rotations: list[np.ndarray]) -> np.ndarray:
    rows = [rotations[i] @ rotations[j].T - np.eye(3)
            for i in range(len(rotations)) for j in range(i + 1, len(rotations))]
    _, _, vt = np.linalg.svd(np.vstack(rows))
    return vt[-1] / np.linalg.norm(vt[-1])


def _axis_from_params(p: np.ndarray) -> np.ndarray:
    # Direction as two angles (spherical coordinates about the initial direction's frame).
    return np.array([np.sin(p[0]) * np.cos(p[1]), np.sin(p[0]) * np.sin(p[1]), np.cos(p[0])])


def fit_turntable_axis(views: Sequence[TurntableView], *, platform_camera_from_board: np.ndarray | None = None,
                       board_thickness_m: float = 0.0, camera_x_axis: np.ndarray = (1.0, 0.0, 0.0),
                       min_span_deg: float = 30.0) -> TurntableAxisResult:
    """Fit the turntable axis (and platform) from board poses at several reported angles.

    Parameters
    ----------
    views : sequence of TurntableView
        At least 3, spanning at least ``min_span_deg`` of reported angle.
    platform_camera_from_board : (4, 4) array, optional
        The board lying flat (printed face up) on the platform; None: the platform surface is
        taken through the lowest board corner seen (a weaker estimate, flagged in the quality).
    board_thickness_m : float
        Thickness of the flat board (its printed face is this far above the platform).
    camera_x_axis : (3,) array
        The camera-frame direction the base x axis is aligned with (projected onto the platform).
    min_span_deg : float

    Raises
    ------
    ScannerError
        Too few views, too small a span of angles, or views that do not turn about one axis.
    """
    views = list(views)
    if len(views) < 3:
        raise ScannerError(f"the turntable axis needs the board at 3 or more angles, got {len(views)}; "
                           f"capture more turntable positions")
    reported = np.array([v.angle_deg for v in views], dtype=float)
    span = float(reported.max() - reported.min())
    if span < min_span_deg:
        raise ScannerError(f"the turntable angles span only {span:.1f} deg (need {min_span_deg:g}); "
                           f"turn the platform further between the views")
    rots = [np.asarray(v.camera_from_board, float)[:3, :3] for v in views]
    axis = _direction(rots)
    phi = np.array([_signed_angle(r @ rots[0].T, axis) for r in rots])
    rel_reported = np.deg2rad(reported - reported[0])
    # The sign that makes the fitted turns follow the reported ones; turns measured in (-180, 180] are
    # unwrapped to the reported angles (a full revolution's views reach 359 deg).
    turns = {s: _unwrap_to(s * phi, rel_reported) for s in (1.0, -1.0)}
    sign = min(turns, key=lambda s: float(np.max(np.abs(turns[s] - rel_reported))))
    axis, phi = sign * axis, turns[sign]
    # Board corners in the camera frame, per view.
    q = [frames.apply(np.asarray(v.camera_from_board, float), np.asarray(v.object_points, float)) for v in views]
    obj = [np.asarray(v.object_points, float) for v in views]
    # Linear estimate of the axis point from the circles of the corners common with view 0.
    a_rows, b_rows = [], []
    keys0 = {tuple(np.round(p, 6)): k for k, p in enumerate(obj[0])}
    for i in range(1, len(views)):
        r = _rot(axis, phi[i])
        for k, p in enumerate(obj[i]):
            k0 = keys0.get(tuple(np.round(p, 6)))
            if k0 is None:
                continue
            a_rows.append(np.eye(3) - r)
            b_rows.append(q[i][k] - r @ q[0][k0])
    if not a_rows:
        raise ScannerError("no board corner is seen at every angle; keep the whole board in view")
    centre = np.linalg.lstsq(np.vstack(a_rows), np.concatenate(b_rows), rcond=None)[0]
    # Joint refinement: direction, point (2 dof across the axis), angles (first one fixed at 0).
    u = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    basis = np.stack([u, np.cross(axis, u), axis], axis=1)        # columns: u, v, axis

    def unpack(p):
        a = basis @ _axis_from_params(p[:2])
        c = centre + basis[:, 0] * p[2] + basis[:, 1] * p[3]
        return a, c, np.concatenate([[0.0], p[4:]])

    # Corners by board id: all views' corners stacked, with the index of their board point.
    allq = np.vstack(q)
    view_of = np.concatenate([np.full(len(pts), i) for i, pts in enumerate(q)])
    _, point_of = np.unique(np.round(np.vstack(obj), 6), axis=0, return_inverse=True)
    point_of = point_of.ravel()
    counts = np.bincount(point_of)
    keep = counts[point_of] > 1

    def residuals(p):
        a, c, ang = unpack(p)
        local = np.empty_like(allq)
        for i in range(len(views)):
            sel = view_of == i
            local[sel] = (allq[sel] - c) @ _rot(a, ang[i])     # rows of R(a, -ang) (q - c): back to view 0
        mean = np.zeros((counts.size, 3))
        np.add.at(mean, point_of, local)
        mean /= counts[:, None]
        return (local - mean[point_of])[keep].ravel()

    p0 = np.concatenate([[1e-9, 0.0, 0.0, 0.0], phi[1:]])
    fit = least_squares(residuals, p0, method="lm", x_scale="jac")
    axis, centre, ang = unpack(fit.x)
    res = fit.fun.reshape(-1, 3)
    dist_mm = np.linalg.norm(res, axis=1) * 1000.0
    # Residual spread of a rigid board: consistency check.
    turn_residual_deg = np.rad2deg(np.abs(ang - rel_reported))
    if np.max(turn_residual_deg) > 20.0:
        raise ScannerError(f"the fitted turns differ from the reported angles by up to {np.max(turn_residual_deg):.1f} "
                           f"deg; check that the board did not move on the platform and the angles are in degrees")
    # Platform plane and the base origin.
    normal_angle = None
    if platform_camera_from_board is not None:
        t = np.asarray(platform_camera_from_board, float)
        n = -t[:3, 2]                                   # board +z points into the board, i.e. down
        if n @ axis < 0:
            raise ScannerError("the platform board faces down; lay it printed face up on the platform")
        p_face = t[:3, 3]
        normal_angle = float(np.rad2deg(np.arccos(np.clip(n @ axis, -1.0, 1.0))))
        p_plane = p_face - n * board_thickness_m
        s = float(n @ (p_plane - centre)) / float(n @ axis)   # axis meets the plane
    else:
        heights = np.concatenate([(pts - centre) @ axis for pts in q])
        s = float(heights.min())
    origin = centre + s * axis
    x = np.asarray(camera_x_axis, float)
    x = x - (x @ axis) * axis
    if np.linalg.norm(x) < 1e-6:
        raise ScannerError("the camera looks along the turntable axis; the base x axis cannot follow it")
    x /= np.linalg.norm(x)
    y = np.cross(axis, x)
    camera_from_turntable0 = frames.make_transform(np.stack([x, y, axis], axis=1), origin)
    camera_from_base = camera_from_turntable0
    names = [v.name for v in views]
    return TurntableAxisResult(
        direction=axis, point=origin, camera_from_base=camera_from_base,
        fitted_angles_deg={n: float(np.rad2deg(a)) for n, a in zip(names, ang)},
        reported_angles_deg={n: float(np.rad2deg(a)) for n, a in zip(names, rel_reported)},
        residual_rms_mm=float(np.sqrt(np.mean(dist_mm ** 2))), residual_max_mm=float(dist_mm.max()),
        platform_normal_angle_deg=normal_angle)
