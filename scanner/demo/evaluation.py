"""Accuracy of a reconstructed mesh against a ground-truth mesh in the same frame.

Both surfaces are sampled uniformly by area (seeded, so reports are
reproducible) and each sample's exact distance to the other mesh's triangles is
computed with Open3D's ``RaycastingScene.compute_distance``. The two directions
answer different questions:

reconstruction -> truth
    How far the scanned surface is from the true one: *accuracy*, and the
    fraction within the threshold, *precision*.
truth -> reconstruction
    How much of the true surface was captured: the distances, and the
    fraction within the threshold, *completeness*.

The F-score is the harmonic mean of precision and completeness (Knapitsch et
al. 2017, "Tanks and Temples") at a threshold that defaults to 0.5 % of the
ground truth's bounding-box diagonal, so objects of different size compare.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
import open3d as o3d

DEFAULT_THRESHOLD_FRACTION = 0.005


@dataclass(frozen=True)
class AccuracyReport:
    """Distances between a reconstruction and the ground truth, metres.

    Distance fields are None when undefined (an empty reconstruction).

    Attributes
    ----------
    accuracy_median_m, accuracy_p90_m : float or None
        Median and 90th percentile of reconstruction -> truth distances.
    completeness_median_m, completeness_p90_m : float or None
        Median and 90th percentile of truth -> reconstruction distances.
    precision : float
        Fraction of the reconstruction's area within ``threshold_m`` of the truth.
    completeness : float
        Fraction of the truth's area within ``threshold_m`` of the reconstruction.
    f_score : float
        Harmonic mean of precision and completeness (0 if both are 0).
    threshold_m : float
        Distance threshold for precision, completeness and F-score.
    diagonal_m : float
        Ground truth's axis-aligned bounding-box diagonal.
    samples : int
        Points sampled on each surface.
    reconstruction_empty : bool
        True if the reconstruction had no triangles (area 0).
    """

    accuracy_median_m: float | None
    accuracy_p90_m: float | None
    completeness_median_m: float | None
    completeness_p90_m: float | None
    precision: float
    completeness: float
    f_score: float
    threshold_m: float
    diagonal_m: float
    samples: int
    reconstruction_empty: bool

    def relative(self) -> dict[str, float | None]:
        """The distance figures divided by the ground truth's bounding-box diagonal."""
        def rel(x: float | None) -> float | None:
            return None if x is None else x / self.diagonal_m
        return {"accuracy_median": rel(self.accuracy_median_m), "accuracy_p90": rel(self.accuracy_p90_m),
                "completeness_median": rel(self.completeness_median_m),
                "completeness_p90": rel(self.completeness_p90_m), "threshold": rel(self.threshold_m)}

    def to_dict(self) -> dict:
        """JSON-ready dictionary, with the figures relative to the diagonal under ``relative_to_diagonal``."""
        d = asdict(self)
        d["relative_to_diagonal"] = self.relative()
        return d


def sample_surface(vertices: np.ndarray, triangles: np.ndarray, count: int, *,
                   seed: int = 0) -> np.ndarray:
    """``count`` points uniformly distributed by area on a triangle mesh, (count, 3) float64.

    Returns an empty (0, 3) array if the mesh has no area.
    """
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if t.size == 0:
        return np.zeros((0, 3))
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    total = area.sum()
    if not total > 0:
        return np.zeros((0, 3))
    rng = np.random.default_rng(seed)
    tri = rng.choice(len(t), size=count, p=area / total)
    r1, r2 = rng.random(count), rng.random(count)
    s = np.sqrt(r1)  # uniform barycentric: (1 - s, s (1 - r2), s r2)
    return ((1 - s)[:, None] * a[tri] + (s * (1 - r2))[:, None] * b[tri] + (s * r2)[:, None] * c[tri])


def distances_to_mesh(points: np.ndarray, vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Exact unsigned distance from each point to the nearest triangle, (N,) float64."""
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.asarray(vertices, dtype=np.float32)),
                        o3d.core.Tensor(np.asarray(triangles, dtype=np.uint32)))
    query = o3d.core.Tensor(np.asarray(points, dtype=np.float32))
    return scene.compute_distance(query).numpy().astype(np.float64)


def evaluate_mesh(vertices: np.ndarray, triangles: np.ndarray, truth_vertices: np.ndarray,
                  truth_triangles: np.ndarray, *, samples: int = 200_000, threshold_m: float | None = None,
                  threshold_fraction: float = DEFAULT_THRESHOLD_FRACTION, seed: int = 0) -> AccuracyReport:
    """Compare a reconstruction with the ground truth (same frame, metres).

    Parameters
    ----------
    vertices, triangles : arrays
        The reconstruction.
    truth_vertices, truth_triangles : arrays
        The ground truth; must have area.
    samples : int
        Points sampled on each surface.
    threshold_m : float, optional
        Distance threshold; default ``threshold_fraction`` times the truth's bounding-box diagonal.
    threshold_fraction : float
        See ``threshold_m``.
    seed : int
        Seed of the sampling.
    """
    tv = np.asarray(truth_vertices, dtype=np.float64).reshape(-1, 3)
    truth_pts = sample_surface(tv, truth_triangles, samples, seed=seed)
    if len(truth_pts) == 0:
        raise ValueError("the ground-truth mesh has no area")
    diagonal = float(np.linalg.norm(tv.max(axis=0) - tv.min(axis=0)))
    threshold = float(threshold_m) if threshold_m is not None else threshold_fraction * diagonal
    recon_pts = sample_surface(vertices, triangles, samples, seed=seed + 1)
    if len(recon_pts) == 0:
        return AccuracyReport(None, None, None, None, 0.0, 0.0, 0.0, threshold, diagonal, samples, True)
    to_truth = distances_to_mesh(recon_pts, tv, truth_triangles)
    to_recon = distances_to_mesh(truth_pts, vertices, triangles)
    precision = float(np.mean(to_truth <= threshold))
    completeness = float(np.mean(to_recon <= threshold))
    f = 2 * precision * completeness / (precision + completeness) if precision + completeness > 0 else 0.0
    return AccuracyReport(float(np.median(to_truth)), float(np.percentile(to_truth, 90)),
                          float(np.median(to_recon)), float(np.percentile(to_recon, 90)),
                          precision, completeness, float(f), threshold, diagonal, samples, False)
