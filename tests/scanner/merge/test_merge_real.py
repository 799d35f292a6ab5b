"""Real laser range scans without poses: ten of Stanford's Cyberware dragon scans registered from scratch."""

from __future__ import annotations

import numpy as np
import pytest

from calibration import frames
from scanner.io.stanford_conf import read_conf
from scanner.merge.scan_inputs import load_scan
from scanner.registration.global_registration import auto_voxel_m, register_globally
from scanner.registration.multiview import RegistrationOptions, register_views
from tests.paths import SHARED_DATA

DRAGON = SHARED_DATA / "range_scans" / "dragon_stand"
TEN = [0, 24, 72, 96, 144, 168, 216, 240, 288, 312]
pytestmark = [pytest.mark.slow, pytest.mark.skipif(not DRAGON.exists(), reason="shared range scans not present")]


def _refine(scans, voxel):
    return register_views(scans, options=RegistrationOptions(
        voxel_m=voxel / 2, max_distances_m=(3 * voxel, 1.5 * voxel, 0.6 * voxel), graph="overlap",
        turntable_sigma_deg=None, max_correction_m=5 * voxel, max_correction_deg=5.0, min_correspondences=50))


def _relative(poses, inputs):
    """world_from_file of each scan relative to the first's."""
    w = [p @ frames.invert(s.file_from_camera) for p, s in zip(poses, inputs)]
    return [frames.invert(w[0]) @ x for x in w]


def test_ten_dragon_views_without_poses_reach_the_refined_stanford_alignment():
    names = [f"dragonStandRight_{k}.ply" for k in TEN]
    conf = read_conf(DRAGON / "dragonStandRight.conf")
    inputs = [load_scan(DRAGON / n) for n in names]
    scans = [s.scan.with_pose(s.file_from_camera) for s in inputs]
    voxel = auto_voxel_m(scans)
    glob = register_globally(scans, names=names)
    assert glob.left_out == []
    tree = [p for p in glob.pairs if p.in_tree]
    assert all(p.overlap > 0.3 for p in tree)
    ours = _relative(_refine([s.with_pose(p) for s, p in zip(scans, glob.poses)], voxel).poses, inputs)
    # The same scans refined from Stanford's .conf alignment reach the same arrangement.
    from_conf = _relative(_refine([s.scan.with_pose(conf[n] @ s.file_from_camera)
                                   for s, n in zip(inputs, names)], voxel).poses, inputs)
    stanford = [frames.invert(conf[names[0]]) @ conf[n] for n in names]
    for a, b, c in zip(ours, from_conf, stanford):
        e = frames.invert(b) @ a
        assert frames.rotation_angle_deg(e[:3, :3]) < 0.01 and np.linalg.norm(e[:3, 3]) < 0.05e-3   # measured 0.003
        s = frames.invert(c) @ a
        assert frames.rotation_angle_deg(s[:3, :3]) < 1.2                                            # measured 0.56
