"""``scanner merge`` end to end: range-grid PLYs with no poses (as another scanner writes them) to one mesh."""

from __future__ import annotations

import json

import numpy as np
import open3d as o3d
import pytest

from calibration import frames
from scanner.cli import main
from scanner.demo.evaluation import distances_to_mesh, sample_surface
from tests.scanner.io.plyfile_grids import write_range_grid
from tests.scanner.registration.test_registration import _blob, _views

plyfile = pytest.importorskip("plyfile")


def _write_grid(path, scan):
    """A Cyberware-style range grid of a scan's own pixel grid, in its camera frame (no pose)."""
    write_range_grid(path, scan.points, scan.valid)


@pytest.fixture(scope="module")
def merged(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("merge")
    views = _views(8, noise_m=5e-5, seed=4)
    names = []
    for k, s in enumerate(views):
        names.append(f"view_{k}.ply")
        _write_grid(tmp / names[-1], s)
    sphere = o3d.geometry.TriangleMesh.create_sphere(radius=0.03, resolution=40).translate([0.0, 0.0, 0.07])
    _write_grid(tmp / "stranger.ply", _views(1, mesh=sphere.compute_vertex_normals(), seed=5)[0])
    paths = [str(tmp / n) for n in names] + [str(tmp / "stranger.ply")]
    return tmp, views, names, paths


def test_merge_without_poses(merged, capsys):
    tmp, views, names, paths = merged
    assert main(["merge", *paths, "--out", str(tmp / "out" / "mesh.ply")]) == 0
    printed = capsys.readouterr().out
    assert "left out" in printed and "stranger.ply" in printed
    poses = json.loads((tmp / "out" / "mesh.poses.json").read_text())
    assert poses["left_out"] == ["stranger.ply"] and set(poses["poses"]) == set(names)
    truth = [s.turntable_from_camera for s in views]
    est = [np.array(poses["poses"][n]) for n in names]
    for p, t in zip(est, truth):
        e = frames.invert(frames.invert(truth[0]) @ t) @ (frames.invert(est[0]) @ p)
        # With merge's automatic scales (1% of the scan for features, half of it for ICP): measured
        # 0.12 mm at most (the registration tests show the finer settings' 0.05 mm).
        assert frames.rotation_angle_deg(e[:3, :3]) < 0.05
        assert np.linalg.norm(e[:3, 3]) < 0.25e-3
    report = json.loads((tmp / "out" / "mesh.report.json").read_text())
    stages = {p["stage"] for p in report["pairs"]}
    assert stages == {"global", "refinement"}
    assert all({"overlap", "residual_mm", "accepted", "reason"} <= set(p) for p in report["pairs"])
    assert report["mesh"]["genus"] == 0
    assert (tmp / "out" / "mesh.conf").exists()
    # The mesh, moved into the blob's frame by view 0's true pose, lies on the blob.
    from scanner.io.ply import read_ply

    mesh = read_ply(tmp / "out" / "mesh.ply")
    blob = _blob()
    v = frames.apply(truth[0], mesh.vertices)
    d = distances_to_mesh(sample_surface(v, mesh.triangles, 20000), np.asarray(blob.vertices),
                          np.asarray(blob.triangles))
    assert np.median(d) < 0.1e-3


def test_merge_with_given_poses_and_errors(merged, tmp_path):
    _, views, names, paths = merged
    poses = tmp_path / "poses.json"
    poses.write_text(json.dumps({n: s.turntable_from_camera.tolist() for n, s in zip(names[:3], views[:3])}))
    assert main(["merge", *paths[:3], "--out", str(tmp_path / "m.ply"), "--poses", str(poses), "--no-refine"]) == 0
    assert main(["merge", *paths[:3], "--out", str(tmp_path / "m.stl")]) == 2
    assert main(["merge", str(tmp_path / "missing.ply"), "--out", str(tmp_path / "m.ply")]) == 2
