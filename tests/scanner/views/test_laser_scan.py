"""Laser triangulation and the turntable laser scan on a small simulated rig, against the ground truth."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibration import frames
from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from calibration.rig_calibration import LaserPlane
from scanner.geometry.laser_triangulation import intersect_rays, triangulate_pixels
from scanner.methods import get_method
from scanner.methods.base import ScanPlan
from scanner.views.laser_sectors import LaserScanOptions, sector_of, sector_scan, sectors_of


def _camera() -> CameraModel:
    cam = CameraModel.from_fov(320, 256, hfov_deg=40.0, dist=np.array([-0.05, 0.02, 4e-4, -3e-4, 0.0]))
    return cam


def test_ray_plane_triangulation_inverts_projection_with_distortion():
    cam = _camera()
    n = np.array([0.85, 0.05, 0.5])
    plane = LaserPlane(n / np.linalg.norm(n), 0.35)
    rng = np.random.default_rng(0)
    # Points on the plane in front of the camera.
    u = np.cross(plane.normal, [0, 1.0, 0])
    u /= np.linalg.norm(u)
    v = np.cross(plane.normal, u)
    pts = plane.distance_m * plane.normal + rng.uniform(-0.1, 0.1, (200, 1)) * u + rng.uniform(-0.1, 0.1, (200, 1)) * v
    pts = pts[pts[:, 2] > 0.2]
    pix, _ = cam.project(pts)
    inside = (pix[:, 0] > 0) & (pix[:, 0] < 319) & (pix[:, 1] > 0) & (pix[:, 1] < 255)
    back, sin_angle = triangulate_pixels(cam, pix[inside], plane)
    assert np.allclose(back, pts[inside], atol=1e-7)
    assert np.all(sin_angle > 0)


def test_grazing_and_backward_rays_are_dropped():
    plane = LaserPlane(np.array([1.0, 0.0, 0.0]), 0.1)
    rays = np.array([[0.5, 0.0, 1.0], [-0.5, 0.0, 1.0], [0.01, 0.0, 1.0]])
    pts, sin_angle = intersect_rays(rays, plane, min_angle_deg=2.0)
    assert np.allclose(pts[0], [0.1, 0.0, 0.2])
    assert np.isnan(pts[1]).all() and np.isnan(pts[2]).all() and sin_angle[2] == 0


def test_sector_scan_of_a_plane_is_exact_and_organised():
    cam = _camera()
    base = frames.invert(frames.look_at(np.array([0.0, -0.6, 0.3]), np.array([0.0, 0.0, 0.1])))
    # Turntable-frame points on a vertical plane y = 0.02, sampled in stripes like a laser sweep.
    xs = np.linspace(-0.05, 0.05, 40)
    zs = np.linspace(0.02, 0.15, 200)
    pts = np.array([[x, 0.02, z] for x in xs for z in zs])
    scan = sector_scan(cam, pts, np.ones(len(pts)), base, 0.0, options=LaserScanOptions())
    assert scan.count > 1000
    world, normals, conf = scan.world_points()
    assert np.allclose(world[:, 1], 0.02, atol=1e-6)
    assert np.all(np.abs(normals[:, 1]) > 0.99) and np.all(conf > 0)
    assert np.allclose(scan.turntable_from_camera, frames.invert(base))


def test_sectors_and_method_stations():
    assert [sector_of(a, 16) for a in (0.0, 22.4, 22.6, 359.9, -0.1)] == [0, 0, 1, 15, 15]
    method = get_method("laser", {"lasers": "2"})
    stations = method.stations(ScanPlan.evenly(48), projector_size=None)
    assert [f.name for f in stations[0].frames] == ["off", "laser0", "laser1"]
    assert [f.lasers for f in stations[0].frames] == [(), (True, False), (False, True)]
    assert method.needs().lasers == 2 and not method.needs().projector


def test_overlapping_sectors_and_stations_without_a_laser_off_frame():
    # Sector j takes [j - overlap, j + 1 + overlap) widths (22.5 deg each here).
    assert sectors_of(5.0, 16, 0.5) == [0, 15]
    assert sectors_of(20.0, 16, 0.5) == [0, 1]
    assert sorted(sectors_of(20.0, 16, 1.0)) == [0, 1, 15]      # overlap 1: three sectors
    assert sectors_of(20.0, 16) == [0] and sectors_of(359.0, 16, 1.0)[0] == 15
    counts = np.bincount(np.concatenate([sectors_of(a, 16, 1.0) for a in np.arange(320) * 1.125]))
    assert np.all(counts == 60)                                  # three sectors' worth of stations each
    method = get_method("laser", {"lasers": "1", "off_frame": "false", "channel": "1", "overlap": "1"})
    stations = method.stations(ScanPlan.evenly(48), projector_size=None)
    assert [f.name for f in stations[0].frames] == ["laser0"]
    assert method.options.scan_options().overlap == 1.0 and method.options.channel == 1
    with pytest.raises(ScannerError, match="channel"):
        get_method("laser", {"channel": "3"})


def test_a_sweep_too_sparse_for_its_sectors_is_refused_before_capture():
    """'scanner demo --method laser --views 8' used to end in an Open3D traceback in fusion."""
    with pytest.raises(ScannerError, match="8 turntable stops is too sparse.*at least 48"):
        get_method("laser").stations(ScanPlan.evenly(8), projector_size=None)
    assert len(get_method("laser", {"sectors": "4"}).stations(ScanPlan.evenly(12), projector_size=None)) == 12


@pytest.mark.slow
def test_simulated_laser_scan_matches_the_truth(tmp_path):
    from scanner.demo.evaluation import distances_to_mesh
    from scanner.demo.run import DemoOptions, run_demo
    from scanner.geometry.range_scan import RangeScan
    from scanner.io.ply import read_ply

    report = run_demo(DemoOptions(out_dir=tmp_path, methods=("laser",), views=36, camera_width=320,
                                  method_options={"sectors": 12}, register=False, true_calibration=True,
                                  progress=False, rig_profile="ideal"))
    tmp_path = tmp_path / "scan_laser"
    truth = read_ply(tmp_path / "ground_truth" / "object_placed.ply")
    labels = json.loads((tmp_path / "scans" / "index.json").read_text())["scans"]
    assert len(labels) == 12
    points = np.concatenate([RangeScan.load(tmp_path / "scans" / f"{label}.npz").world_points()[0]
                             for label in labels])
    diagonal = report["accuracy"]["diagonal_m"]
    d = distances_to_mesh(points, truth.vertices, truth.triangles)
    assert len(points) > 8000
    assert np.median(d) < 0.001 * diagonal              # range-scan points: < 0.1 % of the diagonal
    # The mesh, fused at 4 mm voxels for this 320-pixel camera: coarser.
    assert report["accuracy"]["relative_to_diagonal"]["accuracy_median"] < 0.003
    assert report["accuracy"]["completeness"] > 0.4
