"""Surface colour from the white and black frames: the projector's shading divided out, the albedo kept."""

import numpy as np
import pytest

from calibration import frames
from calibration.camera_model import CameraModel
from calibration.rig_calibration import RigCalibration
from scanner.geometry.range_scan import RangeScan
from scanner.geometry.surface_colour import camera_gamma_of, projector_reference_distance_m, surface_colour

CENTRE = np.array([0.0, 0.02, 0.5])
RADIUS = 0.1
ALBEDO = np.array([0.2, 0.5, 0.8])
GAMMA = 1 / 2.2


def _sphere_view():
    """A camera at the origin looking at a sphere; the projector 0.2 m to its right, on a turntable axis
    0.5 m away (the axis is the camera's y axis through the sphere's centre)."""
    camera = CameraModel.from_fov(160, 120, hfov_deg=40)
    projector = CameraModel.from_fov(64, 48, hfov_deg=40)
    camera_from_projector = frames.look_at(np.array([0.2, 0.0, 0.0]), CENTRE)
    base = frames.make_transform(np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]]), CENTRE)  # base z = camera -y
    calibration = RigCalibration(camera, projector, camera_from_projector, base, source="test")
    ys, xs = np.mgrid[0:120, 0:160].astype(np.float64)
    rays = np.stack([(xs - camera.K[0, 2]) / camera.K[0, 0], (ys - camera.K[1, 2]) / camera.K[1, 1],
                     np.ones_like(xs)], axis=-1)
    a = np.einsum("hwk,hwk->hw", rays, rays)
    b = -2 * rays @ CENTRE
    disc = b * b - 4 * a * (CENTRE @ CENTRE - RADIUS**2)
    hit = disc > 0
    t = np.where(hit, (-b - np.sqrt(np.where(hit, disc, 0))) / (2 * a), np.nan)
    points = rays * t[..., None]
    normals = np.nan_to_num((points - CENTRE) / RADIUS)
    scan = RangeScan(points.astype(np.float32), hit, hit.astype(np.float32), normals.astype(np.float32), camera)
    # What a camera records: linear light, shaded by the projector, plus ambient; gamma-encoded to 16 bits.
    to_light = camera_from_projector[:3, 3] - np.nan_to_num(points)
    d = np.linalg.norm(to_light, axis=2)
    cos = np.clip(np.einsum("hwk,hwk->hw", normals, to_light) / d, 0, None)
    d0 = projector_reference_distance_m(calibration)
    ambient = 0.02 * ALBEDO
    white = np.where(hit[..., None], 0.7 * ALBEDO * (cos * (d0 / d) ** 2)[..., None] + ambient, 0)
    black = np.where(hit[..., None], ambient, 0) * np.ones(3)

    def encode(linear):
        return np.rint(np.clip(linear, 0, 1) ** GAMMA * 65535).astype(np.uint16)

    return scan, calibration, encode(white), encode(black), cos


def test_shading_is_divided_out_and_the_albedo_kept_up_to_one_factor():
    scan, calibration, white, black, cos = _sphere_view()
    rho = surface_colour(white, black, scan, calibration, camera_gamma=GAMMA, min_cos=0.3)
    known = np.isfinite(rho).all(axis=2)
    assert known.sum() > 2000 and not known[scan.valid & (cos < 0.29)].any()
    ratio = rho[known] / ALBEDO                      # the same factor everywhere: 0.7 (the "exposure")
    assert np.allclose(ratio, 0.7, rtol=0.01)
    # Without the correction the brightness would vary with the incidence by far more than that.
    assert cos[known].max() / cos[known].min() > 2.5


def test_grey_frames_give_grey_colour_and_clipped_pixels_none():
    scan, calibration, white, black, _ = _sphere_view()
    grey_w, grey_b = white[..., 1], black[..., 1]
    rho = surface_colour(grey_w, grey_b, scan, calibration, camera_gamma=GAMMA)
    known = np.isfinite(rho).all(axis=2)
    assert np.array_equal(rho[known][:, 0], rho[known][:, 2])
    clipped = white.copy()
    clipped[60, 80] = 65535
    assert np.isnan(surface_colour(clipped, black, scan, calibration, camera_gamma=GAMMA)[60, 80]).all()


def test_the_camera_gamma_comes_from_the_calibration_when_measured():
    _, calibration, _, _, _ = _sphere_view()
    assert camera_gamma_of(calibration) == pytest.approx(1 / 2.2)
    calibration.quality = {"projector_response": {"camera_gamma": 0.5}}
    assert camera_gamma_of(calibration) == 0.5
