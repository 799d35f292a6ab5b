"""An open-bottomed scan is closed by a skirt and a flat cap on the platform."""

import numpy as np

from scanner.fusion import meshing
from scanner.fusion.platform_closure import close_on_platform


def circle(n=64, radius=0.04):
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.stack([radius * np.cos(th), radius * np.sin(th)], axis=1)


def crescent(n=60):
    """A C-shaped outline (counter-clockwise), not star-shaped about its centroid."""
    outer = np.linspace(np.radians(40), np.radians(320), n)
    inner = outer[::-1]
    return np.concatenate([np.stack([0.04 * np.cos(outer), 0.04 * np.sin(outer)], axis=1),
                           np.stack([0.025 * np.cos(inner), 0.025 * np.sin(inner)], axis=1)])


def polygon_area(xy):
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * abs(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def open_cup(outline=None, *, holes=(), n_z=20, z0=0.006, z1=0.08):
    """A prism over ``outline`` (counter-clockwise, with clockwise ``holes``) from z0 to z1, open at the bottom."""
    rings = [circle() if outline is None else outline, *holes]
    verts, tri, ring_tops = [], [], []
    zs = np.linspace(z0, z1, n_z)
    for ring in rings:
        base, m = sum(len(x) for x in verts), len(ring)
        verts.append(np.array([[x, y, z] for z in zs for x, y in ring]))
        for k in range(n_z - 1):
            for i in range(m):
                a, b = base + k * m + i, base + k * m + (i + 1) % m
                tri += [(a, b, b + m), (a, b + m, a + m)]
        ring_tops.append(base + (n_z - 1) * m + np.arange(m))
    # Close the top with earcut (the library the code under test uses for its cap), facing up.
    import mapbox_earcut
    xy = np.concatenate(rings)
    lid = mapbox_earcut.triangulate_float64(xy, np.cumsum([len(r) for r in rings]).astype(np.uint32)).reshape(-1, 3)
    p = xy[lid]
    cross = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0])
    lid[cross < 0] = lid[cross < 0][:, ::-1]
    tri += [tuple(t) for t in np.concatenate(ring_tops)[lid]]
    return np.concatenate(verts), np.array(tri)


def test_closes_open_bottom_on_the_platform():
    v, t = open_cup()
    assert meshing.mesh_stats(v, t).boundary_edges == 64
    v2, t2, closed = close_on_platform(v, t, platform_z_m=0.0)
    assert closed == 1
    stats = meshing.mesh_stats(v2, t2)
    assert stats.watertight
    # The cap lies on the platform and the volume is the full cylinder down to z = 0.
    assert np.isclose(v2[:, 2].min(), 0.0)
    assert np.isclose(abs(meshing.signed_volume(v2, t2)), polygon_area(circle()) * 0.08, rtol=1e-6)


def test_non_star_shaped_rim_is_capped_correctly():
    outline = crescent()
    v, t = open_cup(outline)
    v2, t2, closed = close_on_platform(v, t)
    stats = meshing.mesh_stats(v2, t2)
    assert closed == 1 and stats.watertight
    cap = t2[np.all(v2[t2][:, :, 2] == 0.0, axis=1)]
    # The cap covers exactly the rim polygon (a fan from the centroid would overlap itself),
    # and the closed prism has the prism's volume.
    assert np.isclose(meshing.triangle_areas(v2, cap).sum(), polygon_area(outline), rtol=1e-9)
    assert np.isclose(abs(meshing.signed_volume(v2, t2)), polygon_area(outline) * 0.08, rtol=1e-6)


def test_ring_closes_with_an_annular_cap():
    outer, inner = circle(64, 0.05), circle(40, 0.02)[::-1]
    v, t = open_cup(outer, holes=[inner], z0=0.004)
    assert meshing.mesh_stats(v, t).boundary_edges == 64 + 40
    v2, t2, closed = close_on_platform(v, t)
    assert closed == 2 and meshing.mesh_stats(v2, t2).watertight
    annulus = polygon_area(outer) - polygon_area(inner)
    cap = t2[np.all(v2[t2][:, :, 2] == 0.0, axis=1)]
    assert np.isclose(meshing.triangle_areas(v2, cap).sum(), annulus, rtol=1e-9)
    assert np.isclose(abs(meshing.signed_volume(v2, t2)), annulus * 0.08, rtol=1e-6)


def test_high_rims_are_left_alone():
    v, t = open_cup(z0=0.05, z1=0.1)
    _, t2, closed = close_on_platform(v, t, max_rim_height_m=0.03)
    assert closed == 0 and len(t2) == len(t)
