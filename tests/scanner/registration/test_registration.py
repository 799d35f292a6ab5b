"""Tests of scanner.registration.multiview on ray-cast views of a bumpy, non-symmetric blob and a near-symmetric vase."""

from __future__ import annotations

import dataclasses

import numpy as np
import open3d as o3d
import pytest

from calibration import frames
from calibration.camera_model import CameraModel
from scanner.geometry.range_scan import RangeScan
from scanner.registration.multiview import RegistrationOptions, RegistrationResult, register_views

N_VIEWS = 12
RADIUS_M = 0.06


def _blob() -> o3d.geometry.TriangleMesh:
    """A closed surface with no rotational symmetry: a sphere with radial bumps, on the platform."""
    mesh = o3d.geometry.TriangleMesh.create_sphere(radius=1.0, resolution=80)
    v = np.asarray(mesh.vertices)
    th, ph = np.arctan2(v[:, 1], v[:, 0]), np.arccos(np.clip(v[:, 2], -1, 1))
    r = RADIUS_M * (1 + 0.12 * np.sin(3 * th + 0.4) * np.sin(2 * ph) + 0.08 * np.cos(5 * th) * np.sin(ph) ** 2
                    + 0.06 * np.cos(3 * ph) + 0.05 * np.sin(7 * th + 2 * ph))
    v = v * r[:, None] * np.array([1.0, 0.8, 1.1]) + np.array([0.01, -0.005, 0.07])
    mesh.vertices = o3d.utility.Vector3dVector(v)
    return mesh


def _vase(ripple_m: float = 2e-5) -> o3d.geometry.TriangleMesh:
    """A surface of revolution (belly, waist, flared rim) with a tiny azimuthal ripple: nearly symmetric."""
    n_t, n_z = 720, 140
    th = np.arange(n_t) * 2 * np.pi / n_t
    z = np.linspace(0.0, 0.14, n_z)
    tt, zz = np.meshgrid(th, z)
    r = (0.045 + 0.015 * np.sin(np.pi * zz / 0.1) * (zz < 0.1) + 0.12 * np.maximum(zz - 0.11, 0) ** 2 / 0.03
         + ripple_m * (np.sin(3 * tt + 40 * zz) + np.cos(5 * tt)))
    v = np.stack([r * np.cos(tt), r * np.sin(tt), zz], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_z - 1), np.arange(n_t), indexing="ij")
    a, b = i * n_t + j, i * n_t + (j + 1) % n_t
    tri = np.concatenate([np.stack([a, b, b + n_t], -1), np.stack([a, b + n_t, a + n_t], -1)]).reshape(-1, 3)
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(tri))
    return mesh.compute_vertex_normals()


def _views(n: int = N_VIEWS, *, noise_m: float = 5e-5, seed: int = 0, size_px: tuple[int, int] = (200, 160),
           mesh: o3d.geometry.TriangleMesh | None = None) -> list[RangeScan]:
    """Ray-cast views from a camera 0.45 m away, 25 deg above, the platform rotating by 360/n."""
    cam = CameraModel.from_fov(*size_px, hfov_deg=28.0)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh or _blob()))
    e = np.deg2rad(25.0)
    base_from_camera = frames.look_at([0.45 * np.cos(e), 0, 0.07 + 0.45 * np.sin(e)], [0, 0, 0.07])
    rays_cam = cam.pixel_rays().astype(np.float64)
    rng = np.random.default_rng(seed)
    scans = []
    for k in range(n):
        angle = 360.0 * k / n
        pose = frames.rotation_z(-angle) @ base_from_camera  # turntable_from_camera
        d = frames.rotate(pose, rays_cam)
        o = np.broadcast_to(pose[:3, 3], d.shape)
        hit = scene.cast_rays(o3d.core.Tensor(np.concatenate([o, d], -1).astype(np.float32)))
        t = hit["t_hit"].numpy()
        valid = np.isfinite(t)
        pts = (rays_cam * t[..., None]).astype(np.float32)
        pts[valid] += rng.normal(0, noise_m, (valid.sum(), 3)).astype(np.float32)
        if mesh is None:
            nrm = hit["primitive_normals"].numpy().astype(np.float64)
        else:  # the vertex normals interpolated: a smooth surface, not its facets
            vn = np.asarray(mesh.vertex_normals)[np.asarray(mesh.triangles)[np.minimum(
                hit["primitive_ids"].numpy(), len(mesh.triangles) - 1)]]
            uv = hit["primitive_uvs"].numpy().astype(np.float64)
            nrm = (1 - uv.sum(-1))[..., None] * vn[..., 0, :] + uv[..., 0:1] * vn[..., 1, :] + uv[..., 1:2] * vn[..., 2, :]
            nrm /= np.maximum(np.linalg.norm(nrm, axis=-1, keepdims=True), 1e-12)
        nrm = frames.rotate(frames.invert(pose), nrm)
        nrm *= -np.sign(np.einsum("...i,...i->...", nrm, pts))[..., None]  # towards the sensor
        pts[~valid] = np.nan
        nrm[~valid] = 0
        scans.append(RangeScan(pts, valid, valid.astype(np.float32), nrm.astype(np.float32), cam, pose, angle))
    return scans


def _perturb(scans: list[RangeScan], *, seed: int = 1, keep_first: bool = True) -> tuple[list, list]:
    """Initial poses off by a known rotation about z (+-0.5..1 deg) and a translation (<0.5 mm)."""
    rng = np.random.default_rng(seed)
    out, errors = [], []
    for k, s in enumerate(scans):
        err = np.eye(4)
        if k or not keep_first:
            err = frames.rotation_z(rng.choice([-1, 1]) * rng.uniform(0.5, 1.0))
            err[:3, 3] = rng.uniform(-0.5e-3, 0.5e-3, 3)
        out.append(s.with_pose(err @ s.turntable_from_camera))
        errors.append(err)
    return out, errors


def _turntable_errors(scans: list[RangeScan], sigma_deg: float, *, seed: int) -> list[RangeScan]:
    """Initial poses as from a turntable whose every view's true angle is off by N(0, sigma_deg), view 0's too."""
    rng = np.random.default_rng(seed)
    return [s.with_pose(frames.rotation_z(rng.normal(0.0, sigma_deg)) @ s.turntable_from_camera) for s in scans]


def _relative_errors_deg(poses: list[np.ndarray], truth: list[RangeScan]) -> np.ndarray:
    """Rotation error of each view's pose relative to view 0's (free of the gauge), views 1.. only."""
    t = [s.turntable_from_camera for s in truth]
    return np.array([frames.rotation_angle_deg(frames.invert(frames.invert(t[0]) @ t[i])
                                               @ frames.invert(poses[0]) @ poses[i]) for i in range(1, len(t))])


def _pose_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(deg, mm) of ``a @ inv(b)``: how far a moves the object's points from where b puts them."""
    e = a @ frames.invert(b)
    return frames.rotation_angle_deg(e), float(np.linalg.norm(e[:3, 3]) * 1e3)


# The perturbations below are those of a poor turntable (errors of up to a degree per view),
# and the registration is told so: its plausibility gate and odometry weights follow it.
POOR_TURNTABLE = RegistrationOptions(turntable_sigma_deg=0.7)


@pytest.fixture(scope="module")
def truth() -> list[RangeScan]:
    return _views()


@pytest.fixture(scope="module")
def refined(truth) -> tuple[list[RangeScan], RegistrationResult]:
    initial, _ = _perturb(truth)
    return initial, register_views(initial, options=POOR_TURNTABLE)


def test_recovers_known_rotations(truth, refined):
    initial, result = refined
    before = [_pose_error(s.turntable_from_camera, t.turntable_from_camera) for s, t in zip(initial, truth)]
    after = [_pose_error(p, t.turntable_from_camera) for p, t in zip(result.poses, truth)]
    assert min(d for d, _ in before[1:]) >= 0.5 - 1e-9  # the perturbation is really there
    assert max(d for d, _ in after) < 0.05, after
    assert max(mm for _, mm in after) < 0.2, after
    assert all(e.accepted for e in result.edges)
    assert len(result.edges) == 2 * N_VIEWS  # sequential, loop closure and skip edges
    # the per-view corrections undo the perturbation about z
    for v, (s, t) in zip(result.views[1:], zip(initial[1:], truth[1:])):
        z_err = np.rad2deg(np.arctan2(*(s.turntable_from_camera @ frames.invert(t.turntable_from_camera))[[1, 0], 0]))
        assert v.about_z_deg == pytest.approx(-z_err, abs=0.05)
    for e in result.edges:
        assert e.inlier_rmse_m < 1.5e-3 and e.plane_rmse_m < 2e-4 and e.correspondences > 1000


def test_view_zero_is_the_gauge(truth):
    initial, errors = _perturb(truth, keep_first=False, seed=3)
    result = register_views(initial, options=POOR_TURNTABLE)
    np.testing.assert_array_equal(result.poses[0], initial[0].turntable_from_camera)
    # every view is then consistent with view 0's (wrong) frame
    for p, t in zip(result.poses, truth):
        d, mm = _pose_error(p, errors[0] @ t.turntable_from_camera)
        assert d < 0.05 and mm < 0.2


def test_view_without_overlap_is_rejected_and_does_not_corrupt(truth):
    bad = 5
    initial, _ = _perturb(truth, seed=2)
    # view 5 measures something else entirely: its points are 0.3 m off the object
    s = initial[bad]
    shifted = np.where(s.valid[..., None], s.points + np.float32([0.3, 0.0, 0.0]), np.nan).astype(np.float32)
    initial[bad] = RangeScan(shifted, s.valid, s.confidence, s.normals, s.camera, s.turntable_from_camera)
    result = register_views(initial, options=POOR_TURNTABLE)
    for e in result.edges:
        assert e.accepted == (bad not in (e.source_view, e.target_view)), e
    assert result.views[bad].accepted_edges == 0
    for i, (p, t) in enumerate(zip(result.poses, truth)):
        if i != bad:
            d, mm = _pose_error(p, t.turntable_from_camera)
            assert d < 0.05 and mm < 0.2, (i, d, mm)
    # the rejected view keeps (about) its initial pose relative to its neighbours
    assert result.views[bad].angle_deg < 1.5
    assert np.isfinite(result.poses[bad]).all()


def test_no_refinement_possible_returns_initial_poses(truth):
    initial, _ = _perturb(truth[:3])
    result = register_views(initial, options=RegistrationOptions(min_fitness=1.01))
    assert not any(e.accepted for e in result.edges)
    for p, s in zip(result.poses, initial):
        np.testing.assert_array_equal(p, s.turntable_from_camera)


def test_options_are_validated():
    with pytest.raises(ValueError):
        RegistrationOptions(max_distances_m=(0.002, 0.004))
    with pytest.raises(TypeError):
        RegistrationOptions(0.001)  # keyword-only


def test_inconsistent_skip_edge_is_pruned(truth, monkeypatch):
    """A plausible but wrong ICP result on an uncertain edge is pruned by the line process."""
    from scanner.registration import multiview as registration
    from scanner.registration.alignment_cache import AlignmentCache

    initial, _ = _perturb(truth)
    edges = registration._edge_list(N_VIEWS, RegistrationOptions())
    wrong = [k for k, e in enumerate(edges) if e[2] == "skip"][3]
    pair = (edges[wrong][1], edges[wrong][0])          # (source, target)
    aligned = AlignmentCache.align

    def corrupted(self, pairs, clouds, **kwargs):
        out = aligned(self, pairs, clouds, **kwargs)
        if pair in out:  # 1.5 deg off, within max_correction_deg
            out[pair] = dataclasses.replace(out[pair], transformation=frames.rotation_z(1.5) @ out[pair].transformation)
        return out

    monkeypatch.setattr(AlignmentCache, "align", corrupted)
    result = register_views(initial, options=POOR_TURNTABLE)
    bad = result.edges[wrong]
    assert bad.kind == "skip" and bad.accepted and bad.pruned
    assert sum(e.pruned for e in result.edges) == 1
    after = [_pose_error(p, t.turntable_from_camera) for p, t in zip(result.poses, truth)]
    assert max(d for d, _ in after) < 0.05 and max(mm for _, mm in after) < 0.2


@pytest.mark.parametrize("n", [0, 1, 2])
def test_few_views(truth, n):
    initial, _ = _perturb(truth[::4][:n])
    result = register_views(initial, options=POOR_TURNTABLE)
    assert len(result.poses) == n and len(result.edges) == max(n - 1, 0)
    if n:
        np.testing.assert_array_equal(result.poses[0], initial[0].turntable_from_camera)


@pytest.fixture(scope="module")
def vase_truth() -> list[RangeScan]:
    return _views(12, mesh=_vase(), seed=4)


def test_fusion_with_turntable_on_a_near_symmetric_object(vase_truth):
    """With a good turntable and an object that hardly constrains rotation about the axis, the
    turntable odometry keeps ICP from wandering about the axis, unlike ICP alone.

    Known limit: here the fused median error (~0.07 deg) is still above the initial one (~0.03-0.07
    deg): ICP's estimate along the sliding direction is worse than its point-to-plane information
    claims, so the fusion over-weights it (see scanner.registration.multiview's docstring).
    """
    initial = _turntable_errors(vase_truth, 0.05, seed=12)
    before = float(np.median(_relative_errors_deg([s.turntable_from_camera for s in initial], vase_truth)))
    fused = float(np.median(_relative_errors_deg(register_views(initial).poses, vase_truth)))
    pure = register_views(initial, options=RegistrationOptions(turntable_sigma_deg=None))
    icp = float(np.median(_relative_errors_deg(pure.poses, vase_truth)))
    assert icp > 2 * before, (before, fused, icp)  # ICP alone makes the poses worse
    assert fused < 0.5 * icp, (before, fused, icp)
    assert fused < 2.5 * before, (before, fused, icp)


def test_large_turntable_errors_on_a_featured_object_are_recovered(truth):
    """Large turntable errors (stated as such): ICP on a well-featured object dominates the odometry."""
    initial = _turntable_errors(truth, 0.5, seed=21)
    before = _relative_errors_deg([s.turntable_from_camera for s in initial], truth)
    result = register_views(initial, options=POOR_TURNTABLE)
    after = _relative_errors_deg(result.poses, truth)
    assert np.median(before) > 0.3
    assert after.max() < 0.05, after
    assert all(e.accepted and not e.pruned for e in result.edges)


def test_odometry_information_is_about_the_turntable_axis():
    """A rotation about +z through the turntable origin costs only the about-axis term of an odometry edge."""
    from scanner.registration.multiview import _odometry_information

    opt = RegistrationOptions(turntable_sigma_deg=0.1, turntable_tilt_sigma_deg=0.01, turntable_sigma_m=1e-4)
    info = _odometry_information(opt)
    e = np.array([0, 0, np.deg2rad(0.1), 0, 0, 0])  # one sigma about the axis
    assert e @ info @ e == pytest.approx(1.0)
    assert np.deg2rad(0.01) ** 2 * info[0, 0] == pytest.approx(1.0)
    assert 1e-8 * info[5, 5] == pytest.approx(1.0)


def test_alignments_computed_ahead_give_the_same_poses_and_are_not_recomputed(refined, monkeypatch):
    """Streaming fills an AlignmentCache view by view; registering with it gives the poses of a
    registration from scratch and aligns only what the cache lacks (and what no longer fits)."""
    from scanner.registration import alignment_cache
    from scanner.registration.alignment_cache import AlignmentCache
    from scanner.registration.multiview import icp_settings, ring_pairs

    initial, result = refined
    cache = AlignmentCache()
    n = len(initial)
    for view in range(n):
        cache.prefetch({i: s for i, s in enumerate(initial[:view + 1])}, ring_pairs(n, view, POOR_TURNTABLE),
                       voxel_m=POOR_TURNTABLE.voxel_m, **icp_settings(POOR_TURNTABLE))
    calls = []
    real = alignment_cache.align_pair
    monkeypatch.setattr(alignment_cache, "align_pair", lambda *a, **k: calls.append(1) or real(*a, **k))
    again = register_views(initial, options=POOR_TURNTABLE, cache=cache)
    assert calls == []                                   # every ring edge was computed ahead
    for a, b in zip(again.poses, result.poses):
        assert np.allclose(a, b, atol=1e-9)
    moved = [s.with_pose(frames.rotation_z(0.3) @ s.turntable_from_camera) if i == 2 else s
             for i, s in enumerate(initial)]
    register_views(moved, options=POOR_TURNTABLE, cache=cache)
    assert len(calls) == 4                               # the edges of the changed view, recomputed


def test_coarse_stages_on_coarser_clouds_land_near_the_same_poses(truth, refined, monkeypatch):
    """``coarse_voxel_m`` (opt-in): the stages before the last on clouds downsampled again, each view's
    once for all its pairs; the last stage is unchanged, so the poses stay within its convergence
    tolerance of those without it, and as close to the truth."""
    import dataclasses

    from scanner.registration import alignment_cache

    initial, result = refined
    made = []
    real = alignment_cache.coarse_cloud
    monkeypatch.setattr(alignment_cache, "coarse_cloud", lambda *a, **k: made.append(1) or real(*a, **k))
    coarse = register_views(initial, options=dataclasses.replace(POOR_TURNTABLE, coarse_voxel_m=0.004,
                                                                  coarse_stages=2))
    assert len(made) == len(initial)                     # one coarse cloud per view, not per pair
    for a, b, t in zip(coarse.poses, result.poses, truth):
        d, mm = _pose_error(a, b)
        assert d < 0.005 and mm < 0.02, (d, mm)
        d, mm = _pose_error(a, t.turntable_from_camera)
        assert d < 0.05 and mm < 0.2, (d, mm)
    assert all(e.accepted for e in coarse.edges)
    with pytest.raises(ValueError, match="coarse_voxel_m"):
        RegistrationOptions(coarse_voxel_m=0.0)
    with pytest.raises(ValueError, match="coarse_stages"):
        RegistrationOptions(coarse_voxel_m=0.003, coarse_stages=3)   # the last stage stays on voxel_m
