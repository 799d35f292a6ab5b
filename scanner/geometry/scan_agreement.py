"""How well range scans of one turntable revolution agree where they see the same surface.

Without ground truth (a real capture), the honest accuracy figure is self-consistency: the
surface measured from a view and the same surface measured from another view, each posed in the
turntable frame. Views **half a turn apart** are the hard case: every error of the turntable axis
(its position across the axis, its tilt) and of the angles shows twice over there, while
neighbouring views share the same errors.

:func:`pair_agreement` measures, for every valid point of view ``b``, its distance along the
normal to the surface of view ``a``: ``|n_a . (p_b - p_a)|`` at the ``a`` point ``p_a`` that lies
laterally nearest (in ``a``'s tangent plane) among the ``a`` points within ``gate_m``. Points
count only where the views overlap: that lateral offset within ``lateral_gate_m`` (about the
sample spacing: ``b``'s point lies on the patch ``a`` measured, not beside it), and normals facing
the same side (``n_a . n_b > min_normal_dot``), so that the two faces of a thin part (an ear
seen from the front and, half a turn later, from the back) are not taken for one surface seen
twice. The gate (a search radius) only bounds the distances that can be found: it is no
overlap test, so an offset well inside it is measured in full whatever the gate (a Euclidean
gate alone would cut the distances off at the gate and report less the smaller it is). The
overlap share is reported beside the distances: a wrong axis shows as little overlap as well
as large distances.

:func:`half_turn_agreement` pools this over every pair of views whose angles differ by half a
turn (within half the angular spacing), both ways.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from calibration.turntable_axis import pairs_apart
from scanner.geometry.range_scan import RangeScan


@dataclass(frozen=True)
class Agreement:
    """Distances between views where they overlap (metres).

    Attributes
    ----------
    pairs : int
        View pairs compared.
    points : int
        Points of the compared views (those in the overlap and the rest).
    overlapping : int
        Points within the gate, normals on the same side.
    median_m, p90_m : float
        Of the overlapping points' distances along the normal (NaN when none overlap).
    """

    pairs: int
    points: int
    overlapping: int
    median_m: float
    p90_m: float

    @property
    def overlap_fraction(self) -> float:
        return self.overlapping / self.points if self.points else 0.0

    def to_dict(self) -> dict:
        return {"pairs": self.pairs, "points": self.points, "overlapping": self.overlapping,
                "overlap_fraction": round(self.overlap_fraction, 4),
                "median_mm": round(self.median_m * 1000, 4), "p90_mm": round(self.p90_m * 1000, 4)}


def _pair_distances(a: RangeScan, b: RangeScan, *, gate_m: float, lateral_gate_m: float,
                    min_normal_dot: float, neighbours: int = 8) -> tuple[np.ndarray, int]:
    pa, na, _ = a.world_points()
    pb, nb, _ = b.world_points()
    if len(pa) == 0 or len(pb) == 0:
        return np.zeros(0), len(pb)
    k = min(neighbours, len(pa))
    dist, idx = cKDTree(pa).query(pb, k=k, distance_upper_bound=gate_m)
    dist, idx = dist.reshape(len(pb), k), idx.reshape(len(pb), k)
    found = np.isfinite(dist)
    idx = np.where(found, idx, 0)
    offset = pb[:, None, :] - pa[idx]
    along = np.einsum("ijk,ijk->ij", na[idx], offset)
    lateral = np.where(found, np.linalg.norm(offset - along[..., None] * na[idx], axis=2), np.inf)
    best = np.argmin(lateral, axis=1)
    rows = np.arange(len(pb))
    i = idx[rows, best]
    keep = (lateral[rows, best] <= lateral_gate_m) & (np.einsum("ij,ij->i", na[i], nb) > min_normal_dot)
    return np.abs(along[rows, best][keep]), len(pb)


def _summary(distances: list[np.ndarray], points: int, pairs: int) -> Agreement:
    d = np.concatenate(distances) if distances else np.zeros(0)
    if len(d) == 0:
        return Agreement(pairs, points, 0, float("nan"), float("nan"))
    return Agreement(pairs, points, len(d), float(np.median(d)), float(np.percentile(d, 90)))


def pair_agreement(a: RangeScan, b: RangeScan, *, gate_m: float = 0.01, lateral_gate_m: float = 0.001,
                   min_normal_dot: float = 0.5) -> Agreement:
    """The distances of ``b``'s points to ``a``'s surface where they overlap (one way)."""
    d, n = _pair_distances(a, b, gate_m=gate_m, lateral_gate_m=lateral_gate_m, min_normal_dot=min_normal_dot)
    return _summary([d], n, 1)


def _pooled(scans: Sequence[RangeScan], pairs: list[tuple[int, int]], gate_m: float, lateral_gate_m: float,
            min_normal_dot: float) -> Agreement:
    distances, points = [], 0
    for i, j in pairs:
        for a, b in ((scans[i], scans[j]), (scans[j], scans[i])):
            d, n = _pair_distances(a, b, gate_m=gate_m, lateral_gate_m=lateral_gate_m,
                                   min_normal_dot=min_normal_dot)
            distances.append(d)
            points += n
    return _summary(distances, points, len(pairs))


def half_turn_agreement(scans: Sequence[RangeScan], *, gate_m: float = 0.01, lateral_gate_m: float = 0.001,
                        min_normal_dot: float = 0.5) -> Agreement:
    """:func:`pair_agreement` pooled over every pair of views half a turn apart, both ways."""
    return _pooled(scans, pairs_apart([s.angle_deg for s in scans], 180.0), gate_m, lateral_gate_m,
                   min_normal_dot)


def far_view_agreement(scans: Sequence[RangeScan], *, min_separation_deg: float = 90.0, gate_m: float = 0.01,
                       lateral_gate_m: float = 0.001, min_normal_dot: float = 0.5) -> Agreement:
    """:func:`pair_agreement` pooled over every pair of views at least ``min_separation_deg`` apart.

    A laser sweep with one line sees most of the surface once per revolution, so views exactly
    half a turn apart may share almost nothing; what is seen twice (an upward face near the axis,
    lit before and after the sheet passes the axis) is seen by views 90-180 deg apart.
    """
    a = np.asarray([s.angle_deg for s in scans], float)
    sep = np.abs((a[None, :] - a[:, None] + 180.0) % 360.0 - 180.0)
    i, j = np.nonzero(np.triu(sep >= min_separation_deg - 1e-9, k=1))
    return _pooled(scans, list(zip(i.tolist(), j.tolist())), gate_m, lateral_gate_m, min_normal_dot)


def unsupported_area(vertices: np.ndarray, triangles: np.ndarray, scans: Sequence[RangeScan], *,
                     tolerance_m: float) -> tuple[float, float]:
    """``(area m^2, share of the mesh's area)`` of triangles whose centre is further than ``tolerance_m``
    from every measured point: the surface the meshing made up (closure on the platform, filled holes)."""
    v = np.asarray(vertices, float)
    t = np.asarray(triangles, np.int64)
    if len(t) == 0:
        return 0.0, 0.0
    pts = np.concatenate([s.world_points()[0] for s in scans]) if scans else np.zeros((0, 3))
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    if len(pts) == 0:
        return float(area.sum()), 1.0
    dist, _ = cKDTree(pts).query((a + b + c) / 3.0, distance_upper_bound=tolerance_m)
    far = ~np.isfinite(dist)
    return float(area[far].sum()), float(area[far].sum() / area.sum())
