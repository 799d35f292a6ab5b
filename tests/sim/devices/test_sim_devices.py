"""The simulated devices: lifetimes, turntable mechanics, clock, lasers and the rig factory."""

from __future__ import annotations

import numpy as np
import pytest

from calibration import frames
from drivers.errors import DeviceError, DeviceNotOpenError, DeviceTimeoutError
from drivers.registry import open_rig
from sim.errors import SimConfigError
from tests.sim.helpers import WHITE


def test_devices_refuse_use_outside_with(rig):
    with pytest.raises(DeviceNotOpenError):
        rig.camera.capture()
    with pytest.raises(DeviceNotOpenError):
        rig.projector.show(WHITE)
    with pytest.raises(DeviceNotOpenError):
        rig.turntable.rotate_to(10.0)
    with pytest.raises(DeviceNotOpenError):
        rig.turntable.position_deg
    with pytest.raises(DeviceNotOpenError):
        rig.laser.set_laser(0, True)
    with rig:
        rig.camera.capture()
    with pytest.raises(DeviceNotOpenError):
        rig.camera.capture()


def test_reported_is_commanded_and_backlash_depends_on_direction(make_rig):
    rig = make_rig(angle_error_std_deg=0.0, backlash_deg=0.1)
    world = rig.ground_truth._world
    with rig:
        tt = rig.turntable
        tt.set_motor(True)
        for target, expected_true in [(30.0, 30.0), (45.5, 45.5), (20.0, 20.1), (20.0, 20.1),
                                      (10.0, 10.1), (25.0, 25.0), (-40.0, -39.9)]:
            tt.rotate_to(target)
            assert tt.position_deg == target
            assert world.true_angle_deg == pytest.approx(expected_true, abs=1e-12)
            assert rig.ground_truth.turntable_angle_deg() == pytest.approx(expected_true, abs=1e-12)
        tt.rotate_by(5.0)
        assert tt.position_deg == -35.0 and world.true_angle_deg == pytest.approx(-35.0)


def test_positioning_errors_are_seeded_and_have_the_configured_spread(make_rig):
    def errors(seed):
        rig = make_rig(seed=seed, camera_width=64)
        out = []
        with rig:
            rig.turntable.set_motor(True)
            for k in range(1, 301):
                rig.turntable.rotate_to(k * 1.2)   # always positive: no backlash
                out.append(rig.ground_truth.turntable_angle_deg() - rig.turntable.position_deg)
        return np.array(out)
    e0, e0b, e1 = errors(0), errors(0), errors(1)
    assert np.array_equal(e0, e0b) and not np.array_equal(e0, e1)
    assert np.std(e0) == pytest.approx(0.05, rel=0.2)
    assert abs(np.mean(e0)) < 0.015
    assert abs(np.corrcoef(e0[:-1], e0[1:])[0, 1]) < 0.2, "independent per move, not accumulated"


def test_home_moves_the_reported_zero_not_the_platform(make_rig):
    rig = make_rig(angle_error_std_deg=0.0)
    world, gt = rig.ground_truth._world, rig.ground_truth
    with rig:
        tt = rig.turntable
        tt.set_motor(True)
        tt.rotate_to(40.0)
        pose_before = gt.camera_from_turntable()
        true_before = world.true_angle_deg
        tt.home()
        assert tt.position_deg == 0.0
        assert world.true_angle_deg == true_before
        np.testing.assert_allclose(gt.camera_from_turntable(), pose_before, atol=1e-12)
        assert gt.turntable_angle_deg() == pytest.approx(0.0)
        tt.rotate_to(10.0)
        assert world.true_angle_deg == pytest.approx(50.0)
        # The true base frame is now the homed one: rotated 40 deg from the factory calibration.
        delta = frames.invert(rig.calibration.camera_from_base) @ gt.calibration().camera_from_base
        np.testing.assert_allclose(delta, frames.rotation_z(40.0), atol=1e-12)


def test_moving_with_the_motor_off_is_an_error(rig):
    with rig, pytest.raises(DeviceError, match="motor is off"):
        rig.turntable.rotate_to(10.0)


def test_virtual_clock_timestamps_and_move_durations(make_rig):
    rig = make_rig(turntable_speed_deg_s=20.0, turntable_settle_s=0.5, camera_readout_s=0.03)
    with rig:
        a = rig.camera.capture()
        b = rig.camera.capture()
        assert (a.sequence, b.sequence) == (0, 1)
        assert b.timestamp_s - a.timestamp_s == pytest.approx(a.exposure_s + 0.03)
        rig.turntable.set_motor(True)
        rig.turntable.rotate_to(40.0)
        c = rig.camera.capture()
        assert c.timestamp_s - b.timestamp_s == pytest.approx(b.exposure_s + 0.03 + 40.0 / 20.0 + 0.5)
        rig.camera.exposure_s = 0.5
        with pytest.raises(DeviceTimeoutError):
            rig.camera.capture(timeout_s=0.2)


def test_lasers_are_recorded_in_the_world_and_turned_off_on_close(rig):
    world = rig.ground_truth._world
    with rig:
        assert rig.laser.count == 2
        rig.laser.set_laser(1, True)
        assert world.lasers_on == [False, True]
    assert world.lasers_on == [False, False]


def test_projector_close_darkens_the_world(rig):
    world = rig.ground_truth._world
    with rig:
        rig.projector.show(WHITE)
        assert world.projector_image is not None
        rig.projector.blank()
        assert world.projector_image is None
        rig.projector.show(WHITE)
    assert world.projector_image is None


def test_registry_opens_the_sim_rig_and_rejects_unknown_options(tmp_path):
    rig = open_rig("sim", camera_width=160, seed=3)
    assert rig.camera.resolution == (160, 128)
    assert rig.calibration.source == "simulated-truth"
    assert rig.calibration.camera.width == 160
    with pytest.raises(SimConfigError, match="unknown option"):
        open_rig("sim", camera_width=160, no_such_option=1)
    with pytest.raises(SimConfigError, match="bit_depth"):
        open_rig("sim", camera_width=160, bit_depth=40)
    with pytest.raises(SimConfigError, match="not a number"):
        open_rig("sim", camera_width=160, ambient="lots")
    assert open_rig("sim", camera_width=64, ambient="0.1").ground_truth._world.config.ambient == 0.1


def test_object_from_input_maps_the_input_onto_the_placed_mesh(tmp_path):
    import open3d as o3d
    box = o3d.geometry.TriangleMesh.create_box(0.05, 0.03, 0.08)   # y-up: 3 cm tall after rotation
    box.translate([0.2, 0.3, -0.1])
    path = tmp_path / "box.stl"
    box.compute_triangle_normals()
    o3d.io.write_triangle_mesh(str(path), box)
    rig = open_rig("sim", camera_width=64, object_path=path, up="y")
    from sim.world.placement import load_object_mesh
    v_in, _ = load_object_mesh(path)
    v, _ = rig.ground_truth.object_mesh()
    np.testing.assert_allclose(frames.apply(rig.ground_truth.object_from_input, v_in), v, atol=1e-9)
    assert np.ptp(v[:, 2]) == pytest.approx(0.03, abs=1e-6)
