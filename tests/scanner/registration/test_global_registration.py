"""Global registration from no poses: ray-cast scans of a bumpy blob with noise and partial overlap."""

from __future__ import annotations

import logging

import numpy as np
import open3d as o3d
import pytest

from calibration import frames
from scanner.geometry.range_scan import RangeScan
from scanner.registration.global_registration import GlobalOptions, register_globally
from scanner.registration.multiview import RegistrationOptions, register_views
from tests.scanner.registration.test_registration import _blob, _views

N = 8


def _relative_errors(poses, truth):
    rot, trans = [], []
    for p, t in zip(poses, truth):
        e = frames.invert(frames.invert(truth[0]) @ t) @ (frames.invert(poses[0]) @ p)
        rot.append(frames.rotation_angle_deg(e[:3, :3]))
        trans.append(float(np.linalg.norm(e[:3, 3])))
    return np.array(rot), np.array(trans)


@pytest.fixture(scope="module")
def scans_and_truth():
    # 8 views 45 degrees apart: neighbours overlap partly (about half), opposite views not at all.
    views = _views(N, noise_m=5e-5, seed=3)
    truth = [s.turntable_from_camera for s in views]
    # No poses: each scan's points in its own camera frame.
    return [s.with_pose(np.eye(4)) for s in views], truth


@pytest.fixture(scope="module")
def registered(scans_and_truth):
    scans, _ = scans_and_truth
    glob = register_globally(scans, options=GlobalOptions(voxel_m=0.003))
    posed = [s.with_pose(p) for s, p in zip(scans, glob.poses)]
    refined = register_views(posed, options=RegistrationOptions(
        voxel_m=0.0015, max_distances_m=(0.006, 0.003, 0.0015), graph="overlap", turntable_sigma_deg=None,
        max_correction_deg=5.0, max_correction_m=0.01, min_correspondences=50))
    return glob, refined


def test_global_registration_recovers_known_poses(scans_and_truth, registered):
    _, truth = scans_and_truth
    glob, refined = registered
    assert glob.left_out == []
    rot, trans = _relative_errors(glob.poses, truth)
    assert rot.max() < 2.0 and trans.max() < 0.004          # the basin of ICP
    rot, trans = _relative_errors(refined.poses, truth)
    print("refined rotation errors (deg)", rot.round(4), "translation (mm)", (trans * 1e3).round(4))
    # Measured: max 0.007 deg and 0.051 mm (a 0.15 m blob, 0.05 mm noise, 200x160 pixels): within the issue's
    # 0.05 deg and 0.05% of the diagonal (0.075 mm).
    assert rot.max() < 0.025, rot
    assert trans.max() < 0.1e-3, trans


def test_pairs_report_overlap_and_opposite_views_are_rejected(registered):
    glob, _ = registered
    by_pair = {frozenset((p.source, p.target)): p for p in glob.pairs}
    assert len(by_pair) == N * (N - 1) // 2
    for k in range(N):
        assert by_pair[frozenset((k, (k + 1) % N))].accepted
        opposite = by_pair[frozenset((k, (k + N // 2) % N))]
        assert not opposite.accepted and "overlap" in opposite.reason
    tree = [p for p in glob.pairs if p.in_tree]
    assert len(tree) == N - 1 and all(p.accepted for p in tree)


def test_scan_overlapping_nothing_is_left_out_and_named(scans_and_truth, caplog):
    scans, _ = scans_and_truth
    sphere = o3d.geometry.TriangleMesh.create_sphere(radius=0.03, resolution=40).translate([0.0, 0.0, 0.07])
    stranger = _views(1, mesh=sphere.compute_vertex_normals(), seed=5)[0]
    assert stranger.count > 500
    names = [f"view{k}.ply" for k in range(4)] + ["stranger.ply"]
    with caplog.at_level(logging.WARNING):
        glob = register_globally(scans[:4] + [stranger.with_pose(np.eye(4))], options=GlobalOptions(voxel_m=0.003),
                                 names=names)
    assert glob.left_out == [4] and glob.poses[4] is None
    assert all(p is not None for p in glob.poses[:4])
    assert "stranger.ply overlaps no other scan" in caplog.text


def test_options_are_checked():
    with pytest.raises(ValueError):
        GlobalOptions(min_overlap=0)
    with pytest.raises(ValueError):
        GlobalOptions(matcher="icp")
    with pytest.raises(ValueError):
        RegistrationOptions(graph="star")


def test_unknown_scans_are_unchanged_by_a_single_scan():
    scan = _views(1, seed=2)[0].with_pose(np.eye(4))
    glob = register_globally([scan], options=GlobalOptions(voxel_m=0.003))
    assert glob.left_out == [] and np.allclose(glob.poses[0], np.eye(4))


_ = (RangeScan, _blob)
