"""The TSDF's colour channel: blended with the fusion weights, read back at the surface."""

import numpy as np
import pytest

from scanner.fusion.tsdf import TsdfVolume
from scanner.io.srgb import srgb8_to_linear
from scanner.merge.register_and_fuse import ReconstructOptions, fuse
from tests.scanner.fusion.test_fusion import _camera, _plane_scan, _rays, _sphere_views

RED, BLUE = np.array([0.6, 0.1, 0.1]), np.array([0.1, 0.2, 0.7])


def _coloured(scan, colour):
    return scan.with_colour(np.where(scan.valid[..., None], colour, np.nan))


@pytest.mark.parametrize("confidences", [(0.9, 0.1), (0.2, 0.8)])
def test_colours_blend_with_the_fusion_weights(confidences):
    camera = _camera()
    rays = _rays(camera)
    volume = TsdfVolume(voxel_m=0.002, colour=True)
    volume.integrate(_coloured(_plane_scan(camera, rays, 0.3, confidences[0]), RED))
    volume.integrate(_coloured(_plane_scan(camera, rays, 0.3, confidences[1]), BLUE))
    vertices, _ = volume.extract_mesh()
    central = vertices[np.hypot(vertices[:, 0], vertices[:, 1]) < 0.05]
    colour = volume.colour_at(central)
    expected = (confidences[0] * RED + confidences[1] * BLUE) / sum(confidences)
    assert len(central) > 100 and np.isfinite(colour).all()
    assert np.abs(np.median(colour, axis=0) - expected).max() < 1e-3


def test_pixels_without_colour_leave_the_average_alone_and_far_points_have_none():
    camera = _camera()
    rays = _rays(camera)
    volume = TsdfVolume(voxel_m=0.002, colour=True)
    volume.integrate(_coloured(_plane_scan(camera, rays, 0.3, 0.5), RED))
    volume.integrate(_plane_scan(camera, rays, 0.3, 0.5).with_colour(np.full(camera.shape + (3,), np.nan)))
    vertices, _ = volume.extract_mesh()
    assert np.allclose(np.nanmedian(volume.colour_at(vertices), axis=0), RED, atol=1e-4)
    assert np.isnan(volume.colour_at(np.array([[0.0, 0.0, 0.9]]))).all()
    assert np.isnan(TsdfVolume(voxel_m=0.002).colour_at(vertices[:3])).all()


def test_fused_meshes_carry_srgb_colours_when_the_scans_have_colour():
    scans = _sphere_views(6)
    plain = fuse(scans, ReconstructOptions(voxel_m=0.003, registration=None, close_on_platform=False),
                 progress=False)
    assert plain.colours is None
    mesh = fuse([_coloured(s, RED) for s in scans],
                ReconstructOptions(voxel_m=0.003, registration=None, close_on_platform=False), progress=False)
    assert mesh.colours.shape == (len(mesh.vertices), 3) and mesh.colours.dtype == np.uint8
    assert np.abs(srgb8_to_linear(mesh.colours) - RED).max() < 0.01       # 8-bit sRGB steps
