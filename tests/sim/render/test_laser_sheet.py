"""The simulated laser sheets: geometry of the true planes, rendering, shadows, speckle."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from calibration import frames
from sim.render.laser_sheets import LaserSheetConfig, laser_sheets, true_laser_planes


@pytest.fixture
def lit_rig(make_rig):
    rig = make_rig()
    with rig:
        rig.turntable.set_motor(True)
        rig.turntable.home()
        rig.turntable.rotate_to(25.0)
        yield rig


def test_true_planes_are_vertical_and_contain_the_axis(rig):
    cfg = rig.laser.source.world.config
    planes = true_laser_planes(cfg)
    assert len(planes) == 2
    cam_from_rig = cfg.camera_from_base()
    axis = frames.apply(cam_from_rig, np.array([[0, 0, 0.0], [0, 0, 0.25]]))
    up = frames.rotate(cam_from_rig, np.array([0, 0, 1.0]))
    for p in planes:
        assert np.isclose(np.linalg.norm(p.normal), 1.0) and p.distance_m > 0
        assert np.allclose(axis @ p.normal - p.distance_m, 0, atol=1e-12)
        assert abs(up @ p.normal) < 1e-12
    # +-30 degrees from the camera about the axis: the two sheets meet at 60 degrees.
    assert np.isclose(np.degrees(np.arccos(abs(planes[0].normal @ planes[1].normal))), 60.0)
    # Laser 0 is on the camera's left (-x in the camera frame), laser 1 on its right.
    apexes = [frames.apply(cam_from_rig, s.apex) for s in laser_sheets(cfg)]
    assert apexes[0][0] < 0 < apexes[1][0]


def test_offset_sheets_move_off_the_axis(rig):
    cfg = rig.laser.source.world.config
    plane = true_laser_planes(cfg, LaserSheetConfig(axis_offset_m=0.01))[0]
    axis_point = frames.apply(cfg.camera_from_base(), np.zeros(3))
    assert np.isclose(abs(axis_point @ plane.normal - plane.distance_m), 0.01)


def test_stripe_lies_on_the_true_plane_and_is_bright(lit_rig):
    rig = lit_rig
    truth = true_laser_planes(rig.laser.source.world.config)
    off = rig.camera.capture().image.astype(float)
    rig.laser.set_laser(0, True)
    on = rig.camera.capture().image.astype(float)
    rig.laser.set_laser(0, False)
    diff = on - off
    points = rig.ground_truth.points_camera()
    rows = np.flatnonzero(diff.max(axis=1) > 60)
    assert len(rows) > 80
    cols = diff[rows].argmax(axis=1)
    p = points[rows, cols]
    ok = np.isfinite(p[:, 0])
    dist = np.abs(p[ok] @ truth[0].normal - truth[0].distance_m)
    # Within a pixel's footprint (1.7 mm at 320 px wide) of the sheet.
    assert np.median(dist) < 0.001
    # Well above the ambient light: the stripe is several times brighter than the lit-off surface.
    assert np.median(on[rows, cols]) > 3 * np.median(off[rows, cols])


def test_lasers_off_add_nothing_and_each_laser_lights_its_own_sheet(lit_rig):
    rig = lit_rig
    source = rig.laser.source
    renderer = rig.ground_truth._renderer
    g = renderer.geometry()
    assert source.radiance(renderer, g) is None
    truth = true_laser_planes(source.world.config)
    for i in range(2):
        source.world.lasers_on[:] = [k == i for k in range(2)]
        r = source.radiance(renderer, g)
        lit = r.reshape(-1)[g.index] > 0
        s = g.points_camera[lit] @ truth[i].normal - truth[i].distance_m
        assert lit.sum() > 100 and np.percentile(np.abs(s), 95) < 0.005
    source.world.lasers_on[:] = [False, False]


@pytest.mark.parametrize("laser", [0, 1])
def test_shadowed_points_get_no_laser_light(lit_rig, laser):
    rig = lit_rig
    source = rig.laser.source
    world, sheet = source.world, source.sheets[laser]
    renderer = rig.ground_truth._renderer
    g = renderer.geometry()
    world.lasers_on[:] = [k == laser for k in range(2)]
    radiance = source.radiance(renderer, g).reshape(-1)[g.index]
    world.lasers_on[:] = [False, False]
    # Independent occlusion test: a ray from the apex towards each point near the sheet's centre.
    cam_from_rig = world.config.camera_from_base()
    n_c = frames.rotate(cam_from_rig, sheet.normal)
    apex_c = frames.apply(cam_from_rig, sheet.apex)
    near = np.flatnonzero(np.abs(g.points_camera @ n_c - n_c @ apex_c) < 0.0015)
    tt_from_cam = frames.rotation_z(-g.angle_deg) @ frames.invert(cam_from_rig)
    d = g.points_camera[near] - apex_c
    dist = np.linalg.norm(d, axis=1)
    rays = np.hstack([np.tile(frames.apply(tt_from_cam, apex_c), (len(near), 1)),
                      frames.rotate(tt_from_cam, d / dist[:, None])]).astype(np.float32)
    t_hit = world.scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    blocked = t_hit < dist - 0.002
    facing = np.einsum("ij,ij->i", g.normals_camera[near], -d) > 0
    assert blocked.sum() >= 5 and (~blocked & facing).sum() > 100
    assert np.all(radiance[near[blocked]] == 0)
    assert np.median(radiance[near[~blocked & facing]]) > 0.05


def test_speckle_is_reproducible_per_scene_state(make_rig):
    images = []
    for _ in range(2):
        rig = make_rig(seed=3)
        with rig:
            rig.turntable.set_motor(True)
            rig.turntable.home()
            rig.turntable.rotate_to(10.0)
            rig.laser.set_laser(1, True)
            images.append(rig.camera.capture().image)
    assert np.array_equal(images[0], images[1])
    source = rig.laser.source
    g = rig.ground_truth._renderer.geometry()
    speckle_free = type(source)(source.world, LaserSheetConfig(speckle_contrast=0.0))
    source.world.lasers_on[:] = [False, True]
    a = source._laser_radiance(rig.ground_truth._renderer, g, 1)
    b = speckle_free._laser_radiance(rig.ground_truth._renderer, g, 1)
    source.world.lasers_on[:] = [False, False]
    lit = b > 0
    ratio = a[lit] / b[lit]
    assert abs(ratio.mean() - 1) < 0.05 and 0.1 < ratio.std() < 0.2
