"""Coordinate frames and rigid transforms.

Every length is in metres, every frame right-handed. A 4x4 homogeneous matrix
named ``a_from_b`` maps coordinates in frame *b* to frame *a*:
``p_a = a_from_b @ p_b``; transforms compose as ``a_from_c = a_from_b @ b_from_c``.

The frames, defined here once:

camera
    OpenCV convention: origin at the centre of projection, +x to the right of
    the image, +y down the image, +z along the optical axis into the scene.
projector
    The same convention for the projector, treated as an inverse camera.
turntable
    Fixed to the rotating platform: origin on the rotation axis at the
    platform's top surface, +z up the axis. The scanned object is static in
    this frame, and meshes are exported in it.
base
    Fixed to the rig (does not rotate): the turntable frame at a reported
    angle of zero. With the platform at angle ``theta`` (counter-clockwise
    seen from above, i.e. right-handed about +z),
    ``base_from_turntable = rotation_z(theta)``.
board
    A calibration board (:mod:`calibration.boards`): origin at the outer top-left
    corner of the printed pattern (the top-left corner of the first square), +x
    to the right along the first row, +y down the columns, +z = x cross y into
    the board, so a camera looking at the printed face sees +z pointing away.
"""

from __future__ import annotations

import numpy as np


def rotation_z(angle_deg: float) -> np.ndarray:
    """4x4 rotation by ``angle_deg`` about +z (right-handed)."""
    a = np.deg2rad(angle_deg)
    c, s = np.cos(a), np.sin(a)
    t = np.eye(4)
    t[:2, :2] = [[c, -s], [s, c]]
    return t


def rotation_about_axis(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """3x3 rotation by ``angle_rad`` about the unit vector ``axis`` (Rodrigues)."""
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle_rad) * k + (1 - np.cos(angle_rad)) * (k @ k)


def make_transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """4x4 transform from a 3x3 rotation and a 3-vector translation."""
    t = np.eye(4)
    t[:3, :3] = rotation
    t[:3, 3] = np.asarray(translation, dtype=float).reshape(3)
    return t


def invert(transform: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform."""
    r = transform[:3, :3]
    out = np.eye(4)
    out[:3, :3] = r.T
    out[:3, 3] = -r.T @ transform[:3, 3]
    return out


def _rotate_columns(r: np.ndarray, pts: np.ndarray) -> np.ndarray:
    # Column-wise arithmetic instead of ``pts @ r.T``: for (N, 3) arrays numpy's BLAS call is
    # many times slower (threading overhead on a 3x3 inner dimension).
    x, y, z = pts[..., 0:1], pts[..., 1:2], pts[..., 2:3]
    return x * r[:, 0] + y * r[:, 1] + z * r[:, 2]


def apply(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to points of shape (..., 3); float32 input stays float32."""
    pts = np.asarray(points)
    dt = pts.dtype if pts.dtype.kind == "f" else np.float64
    out = _rotate_columns(transform[:3, :3].astype(dt), pts.astype(dt, copy=False))
    out += transform[:3, 3].astype(dt)
    return out


def rotate(transform: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Apply only the rotation of a 4x4 (or 3x3) transform to vectors of shape (..., 3)."""
    v = np.asarray(vectors)
    dt = v.dtype if v.dtype.kind == "f" else np.float64
    return _rotate_columns(transform[:3, :3].astype(dt), v.astype(dt, copy=False))


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> np.ndarray:
    """``world_from_camera`` for an OpenCV camera at ``eye`` looking at ``target``.

    The image's +y (down) is aligned with ``-up`` as far as the view allows,
    so the world's ``up`` appears at the top of the image.
    """
    eye = np.asarray(eye, dtype=float)
    z = np.asarray(target, dtype=float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, np.asarray(up, dtype=float))
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at: the view direction is parallel to 'up'")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return make_transform(np.stack([x, y, z], axis=1), eye)


def rotation_angle_deg(rotation: np.ndarray) -> float:
    """Angle of a 3x3 rotation matrix, in degrees."""
    c = (np.trace(rotation[:3, :3]) - 1.0) / 2.0
    return float(np.rad2deg(np.arccos(np.clip(c, -1.0, 1.0))))
