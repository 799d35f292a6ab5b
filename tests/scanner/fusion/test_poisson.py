"""Screened Poisson reconstruction of posed scans: on the surface, trimmed where nothing was seen."""

from __future__ import annotations

import numpy as np

from scanner.demo.evaluation import distances_to_mesh, sample_surface
from scanner.fusion.poisson import poisson_mesh
from tests.scanner.registration.test_registration import _blob, _views


def test_poisson_surface_of_known_poses_lies_on_the_object():
    scans = _views(6, noise_m=5e-5, seed=7)
    v, t = poisson_mesh(scans, voxel_m=0.002)
    blob = _blob()
    bv, bt = np.asarray(blob.vertices), np.asarray(blob.triangles)
    d = distances_to_mesh(sample_surface(v, t, 20000, seed=1), bv, bt)
    assert np.median(d) < 0.3e-3 and np.percentile(d, 90) < 1.5e-3
    # Trimmed: nothing is invented far from every measured point (the blob's unseen bottom stays open).
    pts = np.concatenate([s.world_points()[0] for s in scans])
    from scipy.spatial import cKDTree

    far, _ = cKDTree(pts).query(v)
    assert far.max() < 2 * 0.002 + 1e-9
