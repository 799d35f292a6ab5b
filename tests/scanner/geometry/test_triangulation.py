"""Triangulating a known plane recovers it, with distortion on both devices."""

import numpy as np

from calibration import frames
from calibration.camera_model import CameraModel
from scanner.geometry.triangulation import triangulate


def _rig():
    cam = CameraModel(200, 160, [[260, 0, 101], [0, 258, 79], [0, 0, 1]], [-0.08, 0.03, 0.001, -0.001, 0])
    proj = CameraModel(256, 192, [[300, 0, 130], [0, 300, 90], [0, 0, 1]], [0.04, -0.01, 0, 0, 0])
    # Projector 0.2 m to the camera's right, turned 20 degrees towards it.
    rot = frames.rotation_about_axis([0, 1, 0], np.radians(-20))
    camera_from_projector = frames.make_transform(rot, [0.2, 0.01, 0.02])
    return cam, proj, camera_from_projector


def _plane_truth(cam):
    # Plane n . X = d in the camera frame, tilted.
    n = np.array([0.2, -0.3, -1.0])
    n /= np.linalg.norm(n)
    d = -0.55
    rays = cam.pixel_rays().astype(np.float64)
    lam = d / (rays @ n)
    return rays * lam[..., None], n, d


def test_triangulate_known_plane_subpixel():
    cam, proj, c_from_p = _rig()
    truth, n, _d = _plane_truth(cam)
    uv, _z = proj.project(frames.apply(frames.invert(c_from_p), truth))
    inside = (uv[..., 0] > 0) & (uv[..., 0] < proj.width - 1) & (uv[..., 1] > 0) & (uv[..., 1] < proj.height - 1)
    px = np.where(inside, uv[..., 0], np.nan)
    py = np.where(inside, uv[..., 1], np.nan)
    scan = triangulate(cam, proj, c_from_p, px, py)
    assert scan.valid.sum() > 0.5 * inside.sum()
    err = np.linalg.norm(scan.points[scan.valid] - truth[scan.valid], axis=-1)
    assert np.median(err) < 1e-6 and err.max() < 1e-5
    # Normals agree with the plane's (oriented towards the camera: n points away here).
    dots = scan.normals[scan.valid] @ n
    assert np.median(np.abs(dots)) > 0.999
    assert np.all(scan.confidence[scan.valid] > 0)


def test_triangulate_columns_only_and_quantised():
    cam, proj, c_from_p = _rig()
    truth, n, d = _plane_truth(cam)
    uv, _ = proj.project(frames.apply(frames.invert(c_from_p), truth))
    inside = (uv[..., 0] > 0) & (uv[..., 0] < proj.width - 1) & (uv[..., 1] > 0) & (uv[..., 1] < proj.height - 1)
    px = np.where(inside, uv[..., 0], np.nan)
    # Columns only: depth still exact, because it is the column that carries it.
    scan = triangulate(cam, proj, c_from_p, px, np.full_like(px, np.nan))
    err = np.abs((scan.points[scan.valid] @ n) - d)
    assert scan.valid.sum() > 0.5 * inside.sum()
    assert np.median(err) < 1e-5
    # Rounding the column to integers gives plane errors of the size of one projector pixel's depth step.
    scan_q = triangulate(cam, proj, c_from_p, np.round(px), np.round(np.where(inside, uv[..., 1], np.nan)))
    err_q = np.abs((scan_q.points[scan_q.valid] @ n) - d)
    assert 1e-5 < np.median(err_q) < 3e-3


def test_nothing_decoded_gives_an_empty_scan():
    cam = CameraModel.from_fov(32, 24, hfov_deg=40)
    proj = CameraModel.from_fov(40, 30, hfov_deg=40)
    nan = np.full((24, 32), np.nan, np.float32)
    scan = triangulate(cam, proj, frames.make_transform(np.eye(3), [0.2, 0, 0]), nan, nan)
    assert scan.count == 0 and not scan.valid.any()


def test_decoding_outliers_are_dropped_without_runtime_warnings():
    """Random correspondences (a decoder's outliers) meet behind the devices or nearly in parallel: their
    arithmetic overflows, which must not surface as RuntimeWarnings (they broke into progress bars)."""
    import warnings

    cam, proj, c_from_p = _rig()
    truth, _, _ = _plane_truth(cam)
    uv, _ = proj.project(frames.apply(frames.invert(c_from_p), truth))
    rng = np.random.default_rng(0)
    outliers = rng.random(cam.shape) < 0.3
    px = np.where(outliers, rng.uniform(-5 * proj.width, 5 * proj.width, cam.shape), uv[..., 0]).astype(np.float32)
    py = np.where(outliers, rng.uniform(0, proj.height, cam.shape), uv[..., 1]).astype(np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        scan = triangulate(cam, proj, c_from_p, px, py)
    good = scan.valid & ~outliers
    assert good.sum() > 0.4 * (~outliers).sum()
    assert np.median(np.linalg.norm(scan.points[good] - truth[good], axis=-1)) < 1e-5
