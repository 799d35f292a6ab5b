"""CIELAB colour error against the true albedo: known colours give known differences."""

import numpy as np
import open3d as o3d
import pytest

from scanner.demo.colour_evaluation import delta_e76, evaluate_colour, linear_rgb_to_lab
from scanner.io.srgb import linear_to_srgb8


def test_lab_of_white_black_and_a_known_colour():
    lab = linear_rgb_to_lab(np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]))
    assert np.allclose(lab[0], [100, 0, 0], atol=1e-6) and np.allclose(lab[1], 0, atol=1e-6)
    assert np.allclose(lab[2], [53.24, 80.09, 67.20], atol=0.05)       # sRGB red, D65
    assert delta_e76(lab[:1], lab[1:2])[0] == pytest.approx(100)


def test_an_exposure_factor_is_found_and_a_wrong_hue_is_not_hidden_by_it():
    sphere = o3d.geometry.TriangleMesh.create_sphere(radius=0.05, resolution=16)
    v, t = np.asarray(sphere.vertices), np.asarray(sphere.triangles)

    def albedo(points):                              # red above the equator, blue below
        return np.where(points[:, 2:3] > 0, [[0.6, 0.1, 0.1]], [[0.1, 0.2, 0.7]])

    half = linear_to_srgb8(0.5 * albedo(v))          # right colours, half as bright
    report = evaluate_colour(v, half, v, t, albedo)
    assert report.exposure_gain == pytest.approx(2.0, rel=0.02)
    assert report.delta_e_median < 1.0 < report.delta_e_median_as_stored
    swapped = linear_to_srgb8(0.5 * albedo(-v))      # the two colours exchanged
    assert evaluate_colour(v, swapped, v, t, albedo).delta_e_median > 30
    assert evaluate_colour(v + [0, 0, 1.0], half, v, t, albedo, max_distance_m=0.01) is None


def test_the_simulators_patch_colours_are_13_to_153_delta_e_apart():
    # The README's scale for the colour errors: two of the simulator's patch colours differ by CIE76
    # delta E*ab 13-153, median 71 (measured 13.2, 71.4, 153.1 over its 13 colours).
    from sim.world.materials import colour_patches

    points = np.random.default_rng(0).uniform(-0.2, 0.2, (20_000, 3))
    colours = np.unique(colour_patches(patch_m=0.03)(points), axis=0)
    assert len(colours) == 13
    lab = linear_rgb_to_lab(colours)
    i, j = np.triu_indices(len(colours), 1)
    d = delta_e76(lab[i], lab[j])
    assert d.min() == pytest.approx(13, abs=1) and d.max() == pytest.approx(153, abs=2)
    assert np.median(d) == pytest.approx(71, abs=2)
