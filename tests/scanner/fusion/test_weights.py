"""Fusion weights: the edge ramp and the distance term, and integration taking them."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.camera_model import CameraModel
from scanner.fusion.tsdf import TsdfVolume
from scanner.fusion.weights import WeightOptions, edge_distance_px, fusion_weights
from scanner.geometry.range_scan import RangeScan


def _plane(depth_m=0.5, size=(60, 40)):
    cam = CameraModel.from_fov(*size, hfov_deg=30.0)
    valid = np.zeros(cam.shape, bool)
    valid[5:35, 10:50] = True
    z = np.full(cam.shape, depth_m, np.float32)
    z[:, 30:] *= 2.0                                  # the right half twice as far
    pts = np.where(valid[..., None], cam.pixel_rays() * z[..., None], np.nan).astype(np.float32)
    n = np.zeros(cam.shape + (3,), np.float32)
    n[..., 2] = -1
    return RangeScan(pts, valid, valid.astype(np.float32), n, cam)


def test_edge_ramp_and_distance_term():
    scan = _plane()
    w = fusion_weights(scan, options=WeightOptions(edge_ramp_px=3.0, max_distance_gain=10.0))
    assert w[~scan.valid].max() == 0
    d = edge_distance_px(scan.valid)
    assert d[5, 20] == 1 and d[20, 20] > 3
    assert w[5, 20] == pytest.approx(w[20, 20] / 3, rel=1e-5)             # one pixel in: a third of the ramp
    near, far = w[20, 20], w[20, 40]
    z_ref = np.median(scan.depth[scan.valid])
    assert near / far == pytest.approx(((z_ref / 0.5) ** 2) / ((z_ref / 1.0) ** 2), rel=1e-4)
    plain = fusion_weights(scan, options=WeightOptions(edge_ramp_px=0, distance=False))
    np.testing.assert_array_equal(plain, scan.confidence)


def test_integration_uses_the_weights():
    scan = _plane()
    a, b = TsdfVolume(voxel_m=0.004), TsdfVolume(voxel_m=0.004)
    a.integrate(scan)
    w = np.zeros(scan.valid.shape, np.float32)
    assert b.integrate(scan, w) == 0                                      # zero weight: nothing fused
    assert a.integrate(scan, np.ones(scan.valid.shape, np.float32)) > 0
    with pytest.raises(ValueError):
        b.integrate(scan, np.ones((3, 3), np.float32))
