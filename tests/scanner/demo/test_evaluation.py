"""Mesh accuracy evaluation against known geometry."""

import json

import numpy as np
import open3d as o3d
import pytest

from scanner.demo.evaluation import evaluate_mesh, sample_surface

SAMPLES = 20_000


def _sphere(radius):
    m = o3d.geometry.TriangleMesh.create_sphere(radius, resolution=100)  # facets deviate < 10 um
    return np.asarray(m.vertices), np.asarray(m.triangles)


def _square(x0, x1, size=0.1, n=20):
    """A flat square grid mesh in z = 0 from x0 to x1, y from 0 to size."""
    xs, ys = np.meshgrid(np.linspace(x0, x1, n + 1), np.linspace(0, size, n + 1), indexing="ij")
    v = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    i = np.arange(n)[:, None] * (n + 1) + np.arange(n)[None, :]
    i = i.ravel()
    t = np.concatenate([np.stack([i, i + n + 1, i + 1], 1), np.stack([i + 1, i + n + 1, i + n + 2], 1)])
    return v, t


def test_sampling_is_uniform_by_area_and_seeded():
    v, t = _square(0.0, 0.1)
    v[:, 0] = np.where(v[:, 0] > 0.05, 0.05 + (v[:, 0] - 0.05) * 3, v[:, 0])  # right half 3x wider
    p = sample_surface(v, t, 40_000, seed=3)
    assert np.mean(p[:, 0] > 0.05) == pytest.approx(0.75, abs=0.01)
    np.testing.assert_array_equal(p, sample_surface(v, t, 40_000, seed=3))


def test_mesh_against_itself():
    v, t = _sphere(0.05)
    r = evaluate_mesh(v, t, v, t, samples=SAMPLES)
    assert r.accuracy_p90_m < 1e-6 and r.completeness_p90_m < 1e-6
    assert r.f_score == 1.0 and r.precision == 1.0 and r.completeness == 1.0
    assert r.diagonal_m == pytest.approx(np.sqrt(3) * 0.1, rel=1e-3)
    assert r.threshold_m == pytest.approx(0.005 * r.diagonal_m)


def test_sphere_against_a_larger_sphere():
    truth, recon = _sphere(0.05), _sphere(0.051)
    r = evaluate_mesh(*recon, *truth, samples=SAMPLES, threshold_m=0.002)
    assert r.accuracy_median_m == pytest.approx(0.001, abs=2e-5)
    assert r.completeness_median_m == pytest.approx(0.001, abs=2e-5)
    assert r.f_score == 1.0
    tight = evaluate_mesh(*recon, *truth, samples=SAMPLES, threshold_m=0.0005)
    assert tight.f_score == 0.0
    assert tight.relative()["accuracy_median"] == pytest.approx(0.001 / tight.diagonal_m, rel=0.03)


def test_partial_reconstruction_gives_the_expected_completeness():
    truth = _square(0.0, 0.1)
    half = _square(0.0, 0.05)
    r = evaluate_mesh(*half, *truth, samples=SAMPLES)
    # Truth within the threshold of the half: the half itself plus a strip threshold wide.
    expected = 0.5 + r.threshold_m / 0.1
    assert r.completeness == pytest.approx(expected, abs=0.01)
    assert r.precision == 1.0
    assert r.f_score == pytest.approx(2 * expected / (1 + expected), abs=0.01)
    assert r.completeness_p90_m == pytest.approx(0.04, abs=0.002)  # far end of the missing half


def test_empty_reconstruction_is_reported_not_raised():
    truth = _sphere(0.05)
    r = evaluate_mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=int), *truth, samples=SAMPLES)
    assert r.reconstruction_empty and r.f_score == 0.0 and r.accuracy_median_m is None
    d = json.loads(json.dumps(r.to_dict()))
    assert d["completeness"] == 0.0 and d["relative_to_diagonal"]["accuracy_median"] is None
