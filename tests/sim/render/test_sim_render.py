"""The renderer: determinism, photometry, shadows, projector mapping and ground truth."""

from __future__ import annotations

import cv2
import numpy as np
import open3d as o3d
import pytest

from calibration import frames
from sim.rig_config import SimRigConfig
from tests.sim.helpers import BLACK, WHITE, capture, linear

# ``tests.sim.helpers`` holds the shared capture helpers.


def _interior(mask, px=2):
    return cv2.erode(mask.astype(np.uint8), np.ones((2 * px + 1, 2 * px + 1), np.uint8)).astype(bool)


def test_same_seed_same_frames_different_seed_different(make_rig):
    frames_by_seed = {}
    for seed in (0, 0, 1):
        rig = make_rig(seed=seed)
        with rig:
            frames_by_seed.setdefault(seed, []).append(
                [capture(rig, WHITE).image, capture(rig, WHITE).image])
    (a0, a1), (b0, b1) = frames_by_seed[0]
    (c0, _), = frames_by_seed[1]
    assert np.array_equal(a0, b0) and np.array_equal(a1, b1)
    assert not np.array_equal(a0, a1), "consecutive frames have fresh noise"
    assert not np.array_equal(a0, c0)
    assert abs(a0.mean() - c0.mean()) < 0.2, "only the noise differs"


def test_white_lights_the_object_black_shows_only_ambient(rig):
    cfg = rig.ground_truth._world.config
    with rig:
        white = capture(rig, WHITE).image
        black = capture(rig, BLACK).image
        gt = rig.ground_truth
        obj = _interior(gt.object_mask())
        xy, lit = gt.projector_coordinates()
        hit = np.isfinite(xy[..., 0])
    # Ambient only: albedo * ambient, through the sensor model (derived from the config, not the renderer).
    k = cfg.sensitivity_e_per_s() * cfg.camera_exposure_s / cfg.full_well_e
    ambient_dn = 255 * (cfg.object_albedo * cfg.ambient * cfg.projector_peak * k) ** cfg.gamma
    assert np.median(black[obj]) == pytest.approx(ambient_dn, abs=2.5)
    assert np.median(white[obj & lit]) > 3 * ambient_dn
    background = _interior(~hit, 3)
    assert background.sum() > 1000
    assert np.median(black[background]) <= 12 and np.percentile(white[background], 95) < 30


def test_white_matches_lambert_and_inverse_square(rig):
    cfg = rig.ground_truth._world.config
    with rig:
        white = capture(rig, WHITE).image
        gt = rig.ground_truth
        g = rig.ground_truth._renderer.geometry()
    obj = _interior(gt.object_mask()).ravel()
    lit = g.image(g.lit, False).ravel()
    sel = np.isin(g.index, np.flatnonzero(obj & lit))
    p, n = g.points_camera[sel], g.normals_camera[sel]
    centre = cfg.camera_from_projector()[:3, 3]
    to = centre - p
    d = np.linalg.norm(to, axis=1)
    cos = np.einsum("ij,ij->i", n, to) / d
    d0 = np.linalg.norm(centre - frames.apply(cfg.camera_from_base(), cfg.target()))
    radiance = cfg.object_albedo * (cfg.ambient + cos * (d0 / d) ** 2) * cfg.projector_peak
    k = cfg.sensitivity_e_per_s() * cfg.camera_exposure_s / cfg.full_well_e
    expected = 255 * np.clip(radiance * k, 0, 1) ** cfg.gamma
    measured = white.ravel()[g.index[sel]]
    smooth = cos > 0.3   # away from grazing facets, where blur mixes neighbours
    assert np.median(np.abs(measured[smooth] - expected[smooth])) < 3.0
    assert 0.6 * 255 < np.percentile(measured, 99) < 0.9 * 255, "well exposed, not saturated"


def test_shadows_exist_and_are_dark(rig):
    with rig:
        white = capture(rig, WHITE).image
        black = capture(rig, BLACK).image
        gt = rig.ground_truth
        _, lit = gt.projector_coordinates()
        obj = gt.object_mask()
    shadow = _interior(obj & ~lit, 1)
    assert 0.01 < (obj & ~lit).sum() / obj.sum() < 0.5
    assert shadow.sum() > 20
    assert abs(np.median(white[shadow].astype(int)) - np.median(black[shadow].astype(int))) <= 3
    lit_in = _interior(obj & lit, 1)
    assert np.median(white[lit_in]) > np.median(black[lit_in]) + 60


@pytest.mark.parametrize("axis", [0, 1])
def test_ramp_decodes_to_true_projector_coordinate(rig, axis):
    h, w = 768, 1024
    ramp = (np.arange(w if axis == 0 else h) * 255.0 / ((w if axis == 0 else h) - 1)).round().astype(np.uint8)
    image = np.tile(ramp, (h, 1)) if axis == 0 else np.tile(ramp[:, None], (1, w))
    with rig:
        white, black, r = (linear(capture(rig, im).image, rig) for im in (WHITE, BLACK, image))
        xy, lit = rig.ground_truth.projector_coordinates()
    sel = _interior(lit & rig.ground_truth.object_mask(), 2) & (white - black > 0.2)
    decoded = (r - black)[sel] / (white - black)[sel]
    true = xy[..., axis][sel] / ((w if axis == 0 else h) - 1)
    assert sel.sum() > 500
    assert abs(np.mean(decoded - true)) < 0.002   # unbiased: ~2 projector pixels of 1024
    assert np.median(np.abs(decoded - true)) < 0.02  # noise of three 8-bit frames


def test_rgb_pattern_renders_rgb(rig):
    red = np.zeros((768, 1024, 3), np.uint8)
    red[..., 0] = 255
    with rig:
        img = capture(rig, red).image
        grey = capture(rig, WHITE).image
        obj = _interior(rig.ground_truth.object_mask() & rig.ground_truth.projector_coordinates()[1])
    assert img.shape == (256, 320, 3) and grey.shape == (256, 320)
    assert abs(np.median(img[..., 0][obj].astype(int)) - np.median(grey[obj])) <= 3
    assert np.median(img[..., 1][obj]) < 0.5 * np.median(img[..., 0][obj])
    assert np.abs(img[..., 1][obj].astype(int) - img[..., 2][obj]).mean() < 6


def test_gain_saturates_at_full_scale(rig):
    with rig:
        rig.camera.gain = 64.0
        img = capture(rig, WHITE).image
        obj = rig.ground_truth.object_mask()
    assert img.dtype == np.uint8 and img.max() == 255
    assert (img[obj] == 255).mean() > 0.9


def test_exposure_scales_signal(rig):
    with rig:
        a = linear(capture(rig, WHITE).image, rig)
        rig.camera.exposure_s = rig.camera.exposure_s / 2
        b = linear(capture(rig, WHITE).image, rig)
        obj = _interior(rig.ground_truth.object_mask())
    assert np.median(b[obj] / np.maximum(a[obj], 1e-6)) == pytest.approx(0.5, abs=0.03)


def test_ground_truth_depth_points_lie_on_the_surfaces(rig):
    with rig:
        rig.turntable.set_motor(True)
        rig.turntable.rotate_to(37.0)
        gt = rig.ground_truth
        depth, pts, obj = gt.depth_map(), gt.points_camera(), gt.object_mask()
        cal = gt.calibration()
        tt_from_cam = frames.invert(gt.camera_from_turntable())
    hit = depth > 0
    # depth is the camera-frame z of the point the pixel centre sees.
    np.testing.assert_allclose(pts[hit][:, 2], depth[hit], rtol=1e-12)
    np.testing.assert_allclose(pts[hit], depth[hit][:, None] * cal.camera.pixel_rays()[hit], rtol=1e-6)
    # Platform pixels lie on the platform: mostly on its top plane z = 0.
    plat = frames.apply(tt_from_cam, pts[hit & ~obj])
    assert np.mean(np.abs(plat[:, 2]) < 1e-6) > 0.8
    cfg = SimRigConfig()
    assert plat[:, 2].min() > -cfg.platform_thickness_m - 1e-6
    assert np.hypot(plat[:, 0], plat[:, 1]).max() < cfg.platform_radius_m + 1e-6
    # Object pixels lie on the object mesh (in the turntable frame).
    v, f = gt.object_mesh()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32)))
    on_obj = frames.apply(tt_from_cam, pts[obj]).astype(np.float32)
    assert scene.compute_distance(o3d.core.Tensor(on_obj)).numpy().max() < 2e-6


def test_rotation_changes_the_view_and_the_geometry_is_cached(rig):
    with rig:
        r = rig.ground_truth._renderer
        g0 = r.geometry()
        assert r.geometry() is g0
        rig.turntable.set_motor(True)
        rig.turntable.rotate_to(15.0)
        g1 = r.geometry()
        assert g1 is not g0 and g1.angle_deg == rig.ground_truth._world.true_angle_deg
        depth0 = g0.image(g0.points_camera[:, 2], 0.0)
        moved = np.abs(rig.ground_truth.depth_map() - depth0) > 5e-4   # flutes and bumps turned
        assert moved.sum() > 500
