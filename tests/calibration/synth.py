"""Synthetic views of a calibration board through a known camera, for tests with ground truth.

Every camera pixel is undistorted into a ray, the ray meets the board plane, and the board
texture is sampled there (bilinear, 2x supersampled), then blurred and given noise.
"""

from __future__ import annotations

import cv2
import numpy as np

from calibration.camera_model import CameraModel
from calibration.frames import make_transform, rotation_about_axis

_SCALED: dict[tuple, CameraModel] = {}


def _supersampled(camera: CameraModel, factor: int) -> CameraModel:
    key = (camera.width, camera.height, camera.K.tobytes(), camera.dist.tobytes(), factor)
    if key not in _SCALED:  # keeps the undistorted rays of each camera between renders
        _SCALED[key] = camera.scaled(factor)
    return _SCALED[key]


def render_board(camera: CameraModel, board, camera_from_board: np.ndarray, *, blur_px: float = 0.6,
                 noise: float = 2.0, seed: int = 0, background: int = 110, supersample: int = 2,
                 pixels_per_m: float | None = None) -> np.ndarray:
    """A (H, W) uint8 image of ``board`` seen by ``camera`` at ``camera_from_board``."""
    margin_m = board.square_m
    if pixels_per_m is None:
        pixels_per_m = 8.0 / board.square_m * 4  # ~32 texels a square: finer than the camera sees
    tex = board.texture(pixels_per_m=pixels_per_m, margin_m=margin_m).astype(np.float32)
    hi = _supersampled(camera, supersample)
    rays = hi.pixel_rays().reshape(-1, 3).astype(np.float64)
    r, t = camera_from_board[:3, :3], camera_from_board[:3, 3]
    n = r[:, 2]
    s = (n @ t) / (rays @ n)
    pts = (rays * s[:, None] - t) @ r          # board-frame points: R^T (s d - t)
    u = ((pts[:, 0] + margin_m) * pixels_per_m - 0.5).reshape(hi.height, hi.width).astype(np.float32)
    v = ((pts[:, 1] + margin_m) * pixels_per_m - 0.5).reshape(hi.height, hi.width).astype(np.float32)
    bad = ~(s > 0).reshape(hi.height, hi.width)
    u[bad] = -1e6
    img = cv2.remap(tex, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=background)
    img = cv2.resize(img, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
    img = img * 0.8 + 20  # black is not 0, white not 255
    if blur_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_px)
    rng = np.random.default_rng(seed)
    img = img + rng.normal(0, noise, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def board_poses(board, camera: CameraModel, count: int, *, seed: int = 0, distance_m: float | None = None,
                max_tilt_deg: float = 35.0) -> list[np.ndarray]:
    """``count`` varied ``camera_from_board`` poses with the whole board in view."""
    rng = np.random.default_rng(seed)
    w_m, h_m = board.pattern_size_m
    f = float(camera.K[0, 0])
    if distance_m is None:  # the board fills about 55% of the image width
        distance_m = f * w_m / (0.55 * camera.width)
    centre_b = np.array([w_m / 2, h_m / 2, 0.0])
    poses = []
    while len(poses) < count:
        axis = rng.normal(size=3)
        axis[2] *= 0.3
        rot = rotation_about_axis(axis, np.deg2rad(rng.uniform(10, max_tilt_deg)))
        z = distance_m * rng.uniform(0.85, 1.2)
        # board centre somewhere across the image so the corners cover it
        px = rng.uniform(0.3, 0.7, size=2) * (camera.width, camera.height)
        ray = np.linalg.inv(camera.K) @ np.array([px[0], px[1], 1.0])
        centre_c = ray * z
        pose = make_transform(rot, centre_c - rot @ centre_b)
        corners = board.corner_points()
        pix, depth = camera.project(corners @ pose[:3, :3].T + pose[:3, 3])
        margin = 10
        if (np.all(depth > 0) and np.all(pix[:, 0] > margin) and np.all(pix[:, 0] < camera.width - margin)
                and np.all(pix[:, 1] > margin) and np.all(pix[:, 1] < camera.height - margin)):
            poses.append(pose)
    return poses
