"""The built-in object is a closed, consistently outward-oriented, clearly non-convex mesh."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest

from sim.world.objects import builtin_object


def _mesh(v, f):
    return o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(f))


def _signed_volume(v, f):
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    return np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0


@pytest.fixture(scope="module")
def vase():
    return builtin_object()


def test_size_and_resolution(vase):
    v, f = vase
    assert v.dtype == np.float64 and f.dtype == np.int32
    assert 50_000 <= len(f) <= 200_000
    assert v[:, 2].min() == 0.0
    assert 0.15 <= v[:, 2].max() <= 0.17
    assert 0.06 <= np.hypot(v[:, 0], v[:, 1]).max() <= 0.075
    # The README's figures in % of the diagonal divide by this one: 0.236 m (measured 0.2359 m).
    assert np.linalg.norm(np.ptp(v, axis=0)) == pytest.approx(0.236, abs=0.001)


def test_watertight_manifold_outward(vase):
    v, f = vase
    m = _mesh(v, f)
    # (open3d's is_watertight also runs an O(n^2) self-intersection test: done at low resolution below.)
    assert m.is_edge_manifold(allow_boundary_edges=False) and m.is_vertex_manifold()
    # Consistent orientation: every directed edge occurs once, and so does its reverse.
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]).astype(np.int64)
    key = e[:, 0] * len(v) + e[:, 1]
    assert len(np.unique(key)) == len(key)
    assert np.isin(e[:, 1] * len(v) + e[:, 0], key).all()
    assert _signed_volume(v, f) > 0  # positive: normals point outward


def test_not_convex_with_real_concavities(vase):
    v, f = vase
    m = _mesh(v, f)
    hull, _ = m.compute_convex_hull()
    assert _signed_volume(v, f) < 0.85 * hull.get_volume()
    # Flutes: at the belly the radius varies around the circumference by millimetres.
    z = np.abs(v[:, 2] - 0.045) < 0.001
    r = np.hypot(v[z, 0], v[z, 1])
    assert 0.002 < np.ptp(r) < 0.006


def test_low_resolution_is_watertight_and_not_self_intersecting():
    v, f = builtin_object(n_theta=96, n_z=48)
    m = _mesh(v, f)
    assert m.is_watertight() and not m.is_self_intersecting()
    assert m.get_volume() == pytest.approx(_signed_volume(v, f), rel=1e-9)
