"""Mesh topology: Euler characteristic and genus, and removing small handles while keeping real ones."""

from __future__ import annotations

import numpy as np
import open3d as o3d

from scanner.fusion import meshing
from scanner.fusion.topology import remove_small_handles, topology


def _sphere_with_a_tiny_handle():
    """A sphere (r = 5 cm) with two nearby triangles joined by a thin tube: genus 1."""
    m = o3d.geometry.TriangleMesh.create_sphere(radius=0.05, resolution=40)
    v, t = np.asarray(m.vertices), np.asarray(m.triangles)
    c = v[t].mean(axis=1)
    a = int(np.argmin(np.linalg.norm(c - [0.05, 0, 0], axis=1)))
    d = np.linalg.norm(c - c[a], axis=1)
    shares = np.isin(t, t[a]).any(axis=1)
    b = int(np.argmin(np.where(shares | (d < 2.5 * d[shares].max()), np.inf, d)))   # near, not touching
    (p, q, r), (x, y, z) = t[a], t[b][::-1]
    tube = [[p, q, y], [p, y, x], [q, r, z], [q, z, y], [r, p, x], [r, x, z]]
    t = np.concatenate([np.delete(t, [a, b], axis=0), tube])
    edge = float(np.linalg.norm(v[p] - v[q]))
    return v, t, edge


def test_euler_characteristic_and_genus():
    sphere = o3d.geometry.TriangleMesh.create_sphere(radius=1.0, resolution=20)
    torus = o3d.geometry.TriangleMesh.create_torus()
    s = topology(np.asarray(sphere.vertices), np.asarray(sphere.triangles))
    assert (s.euler_characteristic, s.genus, s.components, s.boundary_loops) == (2, 0, 1, 0)
    t = meshing.mesh_stats(np.asarray(torus.vertices), np.asarray(torus.triangles))
    assert (t.euler_characteristic, t.genus) == (0, 1)
    # An open sphere: one triangle missing is a disk's rim.
    o = topology(np.asarray(sphere.vertices), np.asarray(sphere.triangles)[1:])
    assert (o.euler_characteristic, o.genus, o.boundary_loops) == (1, 0, 1)


def test_a_pinch_is_not_a_handle():
    m = o3d.geometry.TriangleMesh.create_sphere(radius=1.0, resolution=10)
    v, t = np.asarray(m.vertices), np.asarray(m.triangles)
    other = t + len(v)
    other[other == len(v)] = 0          # the second sphere touches the first at vertex 0
    chi, genus, pieces, loops = meshing.surface_topology(np.concatenate([t, other]))
    assert (chi, genus, pieces, loops) == (4, 0, 2, 0)


def test_small_handle_is_removed_and_a_real_one_kept():
    v, t, edge = _sphere_with_a_tiny_handle()
    assert topology(v, t).genus == 1
    v2, t2, removed = remove_small_handles(v, t, max_loop_m=8 * edge)
    after = meshing.mesh_stats(v2, t2)
    assert removed == 1 and after.genus == 0 and after.watertight
    # The surface is still the sphere.
    assert abs(np.linalg.norm(v2, axis=1).mean() - 0.05) < 0.002
    torus = o3d.geometry.TriangleMesh.create_torus(torus_radius=0.03, tube_radius=0.01, radial_resolution=40,
                                                   tubular_resolution=20)
    tv, tt = np.asarray(torus.vertices), np.asarray(torus.triangles)
    tv2, tt2, removed = remove_small_handles(tv, tt, max_loop_m=8 * edge)
    assert removed == 0 and topology(tv2, tt2).genus == 1
