"""Mesh clean-up: floating pieces, holes, orientation and the reported statistics."""

import numpy as np
import open3d as o3d
import pytest

from scanner.fusion.meshing import (
    boundary_loops,
    clean_mesh,
    fill_holes,
    mesh_stats,
    remove_small_components,
)

RADIUS_M = 0.05


def _sphere(radius=RADIUS_M, centre=(0.0, 0.0, 0.0), resolution=30):
    m = o3d.geometry.TriangleMesh.create_sphere(radius, resolution=resolution)
    return np.asarray(m.vertices) + centre, np.asarray(m.triangles).astype(np.int64)


def _without_cap(vertices, triangles, z_above):
    centroids = vertices[triangles].mean(axis=1)
    return vertices, triangles[centroids[:, 2] < z_above]


def test_stats_of_a_closed_box():
    box = o3d.geometry.TriangleMesh.create_box(0.1, 0.2, 0.05)
    stats = mesh_stats(np.asarray(box.vertices), np.asarray(box.triangles))
    assert stats.watertight and stats.edge_manifold and stats.oriented
    assert stats.boundary_edges == 0 and stats.components == 1
    assert stats.area_m2 == pytest.approx(2 * (0.1 * 0.2 + 0.1 * 0.05 + 0.2 * 0.05))
    assert stats.volume_m3 == pytest.approx(0.1 * 0.2 * 0.05)
    assert stats.to_dict()["triangles"] == 12


def test_small_floating_pieces_are_removed():
    v1, t1 = _sphere()
    v2, t2 = _sphere(radius=0.004, centre=(0.2, 0.0, 0.0), resolution=6)  # 0.6 % of the area
    vertices = np.vstack([v1, v2])
    triangles = np.vstack([t1, t2 + len(v1)])
    assert mesh_stats(vertices, triangles).components == 2
    kept_v, kept_t, removed = remove_small_components(vertices, triangles, min_area_fraction=0.05)
    assert removed == 1
    assert len(kept_t) == len(t1)
    np.testing.assert_allclose(np.linalg.norm(kept_v, axis=1), RADIUS_M, rtol=1e-9)


def test_a_small_bubble_pinched_onto_the_surface_at_one_vertex_is_removed():
    # Marching cubes leaves such bubbles (a few triangles, closed) sharing one vertex with the surface:
    # one piece by vertices, two surfaces by edges (Euler characteristic 4, not 2).
    v1, t1 = _sphere()
    top = int(np.argmax(v1[:, 2]))
    v2, t2 = _sphere(radius=0.002, centre=v1[top] + (0.0, 0.0, 0.002), resolution=4)
    t2 = t2 + len(v1)
    t2[t2 == len(v1) + int(np.argmin(v2[:, 2]))] = top               # the bubble's lowest vertex is the top one
    vertices, triangles = np.vstack([v1, v2]), np.vstack([t1, t2])
    stats = mesh_stats(vertices, triangles)
    assert stats.components == 1 and stats.watertight and stats.euler_characteristic == 4
    kept_v, kept_t, removed = remove_small_components(vertices, triangles, min_area_fraction=0.05)
    assert removed == 1 and len(kept_t) == len(t1)
    kept = mesh_stats(kept_v, kept_t)
    assert kept.watertight and kept.euler_characteristic == 2 and kept.genus == 0


def test_a_mesh_with_a_hole_becomes_watertight_with_outward_normals():
    vertices, triangles = _without_cap(*_sphere(), z_above=0.04)  # hole of radius 30 mm
    before = mesh_stats(vertices, triangles)
    assert not before.watertight and before.boundary_edges > 0 and before.volume_m3 is None
    clean = clean_mesh(vertices, triangles[:, ::-1], max_hole_radius_m=0.04)  # also inverted winding
    assert clean.stats.watertight and clean.stats.components == 1
    assert clean.filled_triangles > 0
    cap_m3 = np.pi * 0.01**2 * (3 * RADIUS_M - 0.01) / 3  # the flat lid cuts this cap off
    assert clean.stats.volume_m3 == pytest.approx(4 / 3 * np.pi * RADIUS_M**3 - cap_m3, rel=0.03)
    radial = clean.vertices / np.linalg.norm(clean.vertices, axis=1, keepdims=True)
    assert (np.einsum("ij,ij->i", radial, clean.normals) > 0).all()
    np.testing.assert_allclose(np.linalg.norm(clean.normals, axis=1), 1.0)


def test_holes_larger_than_the_limit_stay_open():
    vertices, triangles = _without_cap(*_sphere(), z_above=0.04)
    v, t = fill_holes(vertices, triangles, max_hole_radius_m=0.01)
    assert len(t) == len(triangles)
    assert not mesh_stats(v, t).watertight


def test_empty_mesh():
    clean = clean_mesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    assert clean.stats.triangles == 0 and not clean.stats.watertight


def test_a_rim_pinched_at_a_vertex_splits_into_simple_loops():
    bow_tie = np.array([[0, 1, 2], [0, 3, 4]])  # two triangles touching only at vertex 0
    loops = boundary_loops(bow_tie)
    assert sorted(len(loop) for loop in loops) == [3, 3]
    assert all(len(set(loop.tolist())) == len(loop) for loop in loops)


def test_canonical_order_is_the_same_for_any_vertex_and_triangle_order():
    from scanner.fusion.meshing import canonical_order, signed_volume

    mesh = o3d.geometry.TriangleMesh.create_sphere(radius=0.05, resolution=12)
    v, t = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
    rng = np.random.default_rng(0)
    perm = rng.permutation(len(v))
    inverse = np.empty_like(perm)
    inverse[perm] = np.arange(len(perm))
    v2 = v[perm]
    t2 = inverse[t][rng.permutation(len(t))]
    t2 = np.roll(t2, 1, axis=1)            # the same winding, another starting corner
    a, b = canonical_order(v, t), canonical_order(v2, t2)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert signed_volume(*a) == pytest.approx(signed_volume(v, t), rel=1e-12)   # winding kept
    assert signed_volume(*a) > 0
