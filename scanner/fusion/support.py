"""Which parts of a fused mesh were measured and which were made up.

A watertight mesh from a turntable scan holds surface nobody measured: the cap that
:mod:`scanner.fusion.platform_closure` lays on the platform, the patches hole filling spans, and
whatever the volume extrapolates. A triangle is *measured* if a range-scan point (in its refined
pose) lies within ``radius_m`` of its centroid, otherwise *synthesised*; synthesised triangles
below ``closure_height_m`` are the platform closure, the rest filled holes. Needs no ground truth:
a report states the synthesised area and share beside the accuracy of what was measured.

The test is a hash of the points' cells (edge ``radius_m``): a centroid is measured if its cell
or one of the 26 around it holds a point, i.e. a point lies within one to two radii, which
costs one ``np.unique`` over the points instead of a k-d tree over millions of them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from scanner.fusion.meshing import triangle_areas
from scanner.geometry.range_scan import RangeScan


@dataclass(frozen=True, eq=False)
class MeshSupport:
    """Measured and synthesised parts of a mesh.

    Attributes
    ----------
    measured : (T,) bool
        Per triangle: a measurement supports it.
    closure : (T,) bool
        Synthesised triangles on the platform (below ``closure_height_m``).
    areas_m2 : (T,) float
    radius_m : float
    """

    measured: np.ndarray
    closure: np.ndarray
    areas_m2: np.ndarray
    radius_m: float

    def summary(self) -> dict:
        """JSON-ready areas (m^2) and shares of the total."""
        total = float(self.areas_m2.sum())
        synth = ~self.measured
        filled = synth & ~self.closure

        def area(mask: np.ndarray) -> float:
            return float(self.areas_m2[mask].sum())

        def share(mask: np.ndarray) -> float:
            return area(mask) / total if total > 0 else 0.0

        return {"area_m2": total, "measured_area_m2": area(self.measured),
                "synthesised_area_m2": area(synth), "synthesised_share": share(synth),
                "platform_closure_area_m2": area(self.closure), "platform_closure_share": share(self.closure),
                "filled_area_m2": area(filled), "filled_share": share(filled), "support_radius_m": self.radius_m}


def _keys(cells: np.ndarray) -> np.ndarray:
    c = cells.astype(np.int64) + (1 << 20)
    return (c[:, 0] << 42) | (c[:, 1] << 21) | c[:, 2]


def measured_points(scans: Sequence[RangeScan]) -> np.ndarray:
    """Every valid point of the scans in the turntable frame (their poses), (N, 3)."""
    parts = [s.world_points()[0] for s in scans if s.count]
    return np.concatenate(parts) if parts else np.zeros((0, 3))


def mesh_support(vertices: np.ndarray, triangles: np.ndarray, points: np.ndarray, *, radius_m: float,
                 closure_height_m: float = 0.0) -> MeshSupport:
    """Classify the triangles of a mesh (turntable frame) as measured by ``points`` (N, 3) or synthesised."""
    v = np.asarray(vertices, dtype=np.float64)
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    areas = triangle_areas(v, t) if len(t) else np.zeros(0)
    if len(t) == 0 or len(points) == 0:
        return MeshSupport(np.zeros(len(t), bool), np.zeros(len(t), bool), areas, float(radius_m))
    occupied = np.unique(_keys(np.floor(np.asarray(points) / radius_m)))
    centroid_cells = np.floor(v[t].mean(axis=1) / radius_m).astype(np.int64)
    measured = np.zeros(len(t), bool)
    for offset in np.stack(np.meshgrid(*([np.arange(-1, 2)] * 3), indexing="ij"), axis=-1).reshape(-1, 3):
        keys = _keys(centroid_cells + offset)
        pos = np.clip(np.searchsorted(occupied, keys), 0, len(occupied) - 1)
        measured |= occupied[pos] == keys
    low = v[t][:, :, 2].max(axis=1) <= closure_height_m
    return MeshSupport(measured, ~measured & low, areas, float(radius_m))
