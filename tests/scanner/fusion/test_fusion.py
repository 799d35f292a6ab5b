"""TSDF fusion: analytic range scans of a sphere and a plane, fused and measured."""

import numpy as np
import pytest

from calibration import frames
from calibration.camera_model import CameraModel
from scanner.fusion.meshing import clean_mesh
from scanner.fusion.tsdf import TsdfVolume
from scanner.geometry.range_scan import RangeScan

RADIUS_M = 0.05
CENTRE = np.array([0.003, -0.002, 0.06])


def _camera() -> CameraModel:
    """Strong barrel distortion: ignoring it moves the sphere's rim by about 2 px."""
    return CameraModel.from_fov(160, 120, hfov_deg=60, dist=np.array([-0.3, 0.05, 0.001, -0.001, 0.0]))


def _rays(camera: CameraModel) -> np.ndarray:
    """(H, W, 3) rays (x/z, y/z, 1) through pixel centres, inverting ``camera.distort`` by fixed point."""
    ys, xs = np.mgrid[0 : camera.height, 0 : camera.width].astype(np.float64)
    kinv = np.linalg.inv(camera.K)
    xd = kinv[0, 0] * xs + kinv[0, 1] * ys + kinv[0, 2]
    yd = kinv[1, 1] * ys + kinv[1, 2]
    x, y = xd.copy(), yd.copy()
    for _ in range(100):
        fx, fy = camera.distort(x, y)
        x, y = x - (fx - xd), y - (fy - yd)
    fx, fy = camera.distort(x, y)
    assert max(np.abs(fx - xd).max(), np.abs(fy - yd).max()) < 1e-10
    return np.stack([x, y, np.ones_like(x)], axis=-1)


def _scan(camera, rays, turntable_from_camera, z, normals, confidence) -> RangeScan:
    valid = np.isfinite(z)
    pts = rays * np.where(valid, z, np.nan)[..., None]
    return RangeScan(pts.astype(np.float32), valid, np.where(valid, confidence, 0).astype(np.float32),
                     np.where(valid[..., None], normals, 0).astype(np.float32), camera,
                     turntable_from_camera)


def sphere_scan(camera, rays, turntable_from_camera, *, noise_m, rng) -> RangeScan:
    """Ray-sphere intersection at every pixel; confidence = cosine of the incidence angle."""
    c = frames.apply(frames.invert(turntable_from_camera), CENTRE)
    a = np.einsum("hwk,hwk->hw", rays, rays)
    b = -2.0 * rays @ c
    disc = b * b - 4 * a * (c @ c - RADIUS_M**2)
    hit = disc > 0
    z = np.where(hit, (-b - np.sqrt(np.where(hit, disc, 0.0))) / (2 * a), np.nan)
    z = z + rng.normal(0.0, noise_m, z.shape)
    normals = (rays * z[..., None] - c) / RADIUS_M
    cos = -np.einsum("hwk,hwk->hw", normals, rays) / np.sqrt(a)
    return _scan(camera, rays, turntable_from_camera, z, normals, np.clip(np.nan_to_num(cos), 0, 1))


def _sphere_views(count: int, seed: int = 0) -> list[RangeScan]:
    camera, rng = _camera(), np.random.default_rng(seed)
    rays = _rays(camera)
    scans = []
    for i in range(count):
        a = 2 * np.pi * i / count
        eye = CENTRE + np.array([0.18 * np.cos(a), 0.18 * np.sin(a), 0.12 if i % 2 else -0.05])
        scans.append(sphere_scan(camera, rays, frames.look_at(eye, CENTRE), noise_m=0.0002, rng=rng))
    return scans


def test_fused_sphere_lies_on_the_true_radius_and_closes():
    voxel = 0.002
    volume = TsdfVolume(voxel_m=voxel)
    for scan in _sphere_views(8):
        assert volume.integrate(scan) > 0
    vertices, triangles = volume.extract_mesh()
    radial_error = np.abs(np.linalg.norm(vertices - CENTRE, axis=1) - RADIUS_M)
    # Measured 0.06 and 0.19 voxel; projecting without the distortion gives 0.14 and 0.31.
    assert np.median(radial_error) < 0.1 * voxel
    assert np.percentile(radial_error, 95) < 0.25 * voxel
    # No view looks up at the bottom: an open cap there, closed by meshing.
    clean = clean_mesh(vertices, triangles, max_hole_radius_m=0.04)
    assert clean.stats.watertight
    assert clean.stats.volume_m3 == pytest.approx(4 / 3 * np.pi * RADIUS_M**3, rel=0.03)
    outward = np.einsum("ij,ij->i", clean.normals, clean.vertices - CENTRE)
    assert (outward > 0).mean() > 0.99


def test_growing_the_block_table_does_not_change_the_result():
    scan = _sphere_views(1)[0]
    meshes = []
    for blocks in (4, 20_000):
        volume = TsdfVolume(voxel_m=0.002, block_count=blocks)
        volume.integrate(scan)
        meshes.append(volume.extract_mesh())
    assert len(meshes[0][0]) > 1000
    # Extraction is multi-threaded; the mesh comes out in canonical order, so it is identical.
    (v0, t0), (v1, t1) = meshes
    np.testing.assert_array_equal(v0, v1)
    np.testing.assert_array_equal(t0, t1)


def _plane_scan(camera, rays, depth_m, confidence) -> RangeScan:
    z = np.full(camera.shape, depth_m)
    normals = np.broadcast_to([0.0, 0.0, -1.0], camera.shape + (3,))
    return _scan(camera, rays, np.eye(4), z, normals, np.full(camera.shape, confidence))


@pytest.mark.parametrize("confidences", [(0.9, 0.1), (0.1, 0.9)])
def test_confidence_weights_pull_the_surface_towards_the_confident_scan(confidences):
    camera = _camera()
    rays = _rays(camera)
    near, far = 0.300, 0.304  # inconsistent by half the 8 mm truncation distance
    volume = TsdfVolume(voxel_m=0.002)
    volume.integrate(_plane_scan(camera, rays, near, confidences[0]))
    volume.integrate(_plane_scan(camera, rays, far, confidences[1]))
    vertices, _ = volume.extract_mesh()
    central = vertices[np.hypot(vertices[:, 0], vertices[:, 1]) < 0.03]
    expected = (confidences[0] * near + confidences[1] * far) / sum(confidences)
    assert len(central) > 100
    assert np.median(central[:, 2]) == pytest.approx(expected, abs=0.0002)  # the plain mean is 0.302


def test_empty_scan_and_empty_volume():
    camera = _camera()
    volume = TsdfVolume(voxel_m=0.002)
    scan = _plane_scan(camera, _rays(camera), 0.3, 0.0)  # valid points, but zero confidence
    assert volume.integrate(scan) == 0
    vertices, triangles = volume.extract_mesh()
    assert vertices.shape == (0, 3) and triangles.shape == (0, 3)
    with pytest.raises(ValueError):
        TsdfVolume(voxel_m=0.0)


def test_a_volume_with_nothing_to_mesh_gives_an_empty_mesh():
    """Open3D 0.20 raises 'SetVertexColors ... Tensor has shape {0}' here (the laser demo with 8 views did)."""
    camera = _camera()
    volume = TsdfVolume(voxel_m=0.002)
    assert volume.integrate(_plane_scan(camera, _rays(camera), 0.3, 0.05)) > 0
    vertices, triangles = volume.extract_mesh(weight_threshold=0.5)  # every voxel below the threshold
    assert vertices.shape == (0, 3) and triangles.shape == (0, 3)
    assert len(volume.extract_mesh(weight_threshold=0.01)[1]) > 0
