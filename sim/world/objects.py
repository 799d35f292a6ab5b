"""The built-in test object: a procedural fluted vase with a recessed top.

The surface is a revolved profile with detail, sampled on a (theta, profile)
grid of rings and closed by a vertex at each pole, so the mesh is watertight,
edge-manifold and consistently oriented with outward normals by construction.
Features, chosen to exercise a structured-light scanner:

* a belly and a waist (concave profile);
* twelve narrow flutes on the belly (concave grooves about 3 mm deep, which
  cast projector shadows and hide from the camera at oblique views);
* two raised beads (1.5 mm high, about 3 mm wide) and a recessed band
  (2.5 mm deep, 8 mm wide) around the neck;
* six round bumps (about 4 mm radius, 2 mm high) between the flutes;
* a dish 20 mm deep in the top, inside a flared lip.

The object is about 0.16 m tall with a maximum radius of about 0.066 m, stands
on a flat bottom at z = 0 and is centred on the z axis (metres).
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import PchipInterpolator

HEIGHT_M = 0.16
_DISH_DEPTH_M = 0.02
_LIP_M = 0.006
# Base profile: (z, radius) control points of the outer wall, metres.
_PROFILE = np.array([[0.0, 0.045], [0.02, 0.055], [0.05, 0.062], [0.08, 0.057], [0.105, 0.040],
                     [0.125, 0.033], [0.145, 0.037], [0.16, 0.046]])


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _band(z: np.ndarray, lo: float, hi: float, edge: float) -> np.ndarray:
    """1 inside [lo, hi], 0 outside, with smooth edges of width ``edge``."""
    return _smoothstep((z - lo) / edge + 0.5) * _smoothstep((hi - z) / edge + 0.5)


def outer_radius(theta: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Radius of the outer wall at azimuth ``theta`` (rad) and height ``z`` (m), broadcasting."""
    theta, z = np.broadcast_arrays(np.asarray(theta, float), np.asarray(z, float))
    r = PchipInterpolator(_PROFILE[:, 0], _PROFILE[:, 1])(z)
    # Flutes: narrow grooves (cos^8 peaks) on the belly, fading out at both ends.
    groove = np.cos(6.0 * theta) ** 2
    r = r - 0.003 * groove**4 * _band(z, 0.012, 0.092, 0.012)
    # Beads and a recessed band (Gaussian / smoothed-box profiles in z).
    for zc in (0.010, 0.100):
        r = r + 0.0015 * np.exp(-0.5 * ((z - zc) / 0.0009) ** 2)
    r = r - 0.0025 * _band(z, 0.118, 0.126, 0.0015)
    # Bumps midway between flutes (every other gap), on a ring at z = 0.06 m.
    for k in range(6):
        tc = (2 * k + 0.5) * (np.pi / 6)
        dt = np.angle(np.exp(1j * (theta - tc)))
        arc = dt * 0.06
        d2 = arc**2 + (z - 0.06) ** 2
        r = r + 0.002 * np.exp(-0.5 * d2 / 0.002**2)
    return r


def _rings(n_theta: int, n_z: int) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Rings of vertices along the profile, from the bottom centre to the dish centre."""
    theta = np.arange(n_theta) * (2 * np.pi / n_theta)
    rings = []
    r_bottom = outer_radius(theta, np.zeros_like(theta))
    n_cap = max(4, n_z // 16)
    for f in np.linspace(0.0, 1.0, n_cap + 1)[1:-1]:          # bottom disc, inside the edge
        rings.append((f * r_bottom, np.zeros(n_theta)))
    for z in np.linspace(0.0, HEIGHT_M, n_z + 1):             # outer wall, edge to rim
        rings.append((outer_radius(theta, np.full(n_theta, z)), np.full(n_theta, z)))
    r_rim = outer_radius(theta, np.full(n_theta, HEIGHT_M))
    r_in = r_rim - _LIP_M
    rings.append((r_in, np.full(n_theta, HEIGHT_M)))           # flat top of the lip
    n_dish = max(6, n_z // 8)
    for a in np.linspace(0.0, np.pi / 2, n_dish + 1)[1:-1]:   # quarter-ellipse dish
        rings.append((r_in * np.cos(a), np.full(n_theta, HEIGHT_M - _DISH_DEPTH_M * np.sin(a))))
    poles = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, HEIGHT_M - _DISH_DEPTH_M]])
    pts = [np.stack([r * np.cos(theta), r * np.sin(theta), z], axis=1) for r, z in rings]
    return pts, poles, theta


def builtin_object(*, n_theta: int = 384, n_z: int = 192) -> tuple[np.ndarray, np.ndarray]:
    """The built-in vase as a watertight triangle mesh.

    Parameters
    ----------
    n_theta : int
        Vertices per ring (azimuthal samples); 384 gives about 1 mm spacing at the belly.
    n_z : int
        Rings along the outer wall; 192 gives 0.83 mm spacing in height.

    Returns
    -------
    vertices : (N, 3) float64
        Metres, bottom at z = 0, centred on the z axis.
    triangles : (M, 3) int32
        Counter-clockwise seen from outside (outward normals).
    """
    if n_theta < 12 or n_z < 16:
        raise ValueError(f"builtin_object needs n_theta >= 12 and n_z >= 16, got {n_theta}, {n_z}")
    rings, poles, _ = _rings(n_theta, n_z)
    n_rings = len(rings)
    vertices = np.concatenate([poles[:1], *rings, poles[1:]])
    j = np.arange(n_theta)
    j1 = (j + 1) % n_theta
    first = 1
    last_pole = 1 + n_rings * n_theta
    tris = [np.stack([np.zeros(n_theta, int), first + j1, first + j], axis=1)]   # bottom fan
    for k in range(n_rings - 1):
        a, b = first + k * n_theta, first + (k + 1) * n_theta
        tris.append(np.stack([a + j, a + j1, b + j1], axis=1))
        tris.append(np.stack([a + j, b + j1, b + j], axis=1))
    a = first + (n_rings - 1) * n_theta
    tris.append(np.stack([a + j, a + j1, np.full(n_theta, last_pole)], axis=1))  # dish fan
    return vertices.astype(np.float64), np.concatenate(tris).astype(np.int32)
