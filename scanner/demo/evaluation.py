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


def f_score(precision: float, recall: float) -> float:
    """The harmonic mean of precision and recall (completeness); 0 when both are 0."""
    return 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0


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
    f = f_score(precision, completeness)
    return AccuracyReport(float(np.median(to_truth)), float(np.percentile(to_truth, 90)),
                          float(np.median(to_recon)), float(np.percentile(to_recon, 90)),
                          precision, completeness, float(f), threshold, diagonal, samples, False)


# --- Honest figures: over the surface the scan observed, and apart what it synthesised -------------------
@dataclass(frozen=True)
class ObservedReport:
    """Accuracy and completeness over what a scan could see, and what it made up.

    The *observed* true surface is what the cameras saw lit in at least one station, decided from
    the ground truth alone (``observed_fraction``, per truth triangle, from the simulator's
    ``ground_truth/observed_*.npy``); the *measured* reconstruction is what range-scan points
    support (:mod:`scanner.fusion.support`), the rest is *synthesised* (platform closure, filled
    holes) and reported apart.

    Attributes
    ----------
    accuracy_median_m, accuracy_p90_m : float or None
        Measured reconstruction -> truth distances.
    completeness : float
        Fraction of the observed true area within ``threshold_m`` of the measured reconstruction.
    completeness_median_m : float or None
    precision, f_score : float
        Of the measured reconstruction against the truth, and with ``completeness``.
    observed_share : float
        Observed share of the true surface's area.
    synthesised_accuracy_median_m : float or None
        Synthesised reconstruction -> truth (how good the made-up part happens to be).
    threshold_m, diagonal_m : float
    """

    accuracy_median_m: float | None
    accuracy_p90_m: float | None
    completeness: float
    completeness_median_m: float | None
    precision: float
    f_score: float
    observed_share: float
    synthesised_accuracy_median_m: float | None
    threshold_m: float
    diagonal_m: float

    def to_dict(self) -> dict:
        d = asdict(self)
        rel = None if self.accuracy_median_m is None else self.accuracy_median_m / self.diagonal_m
        d["relative_to_diagonal"] = {"accuracy_median": rel}
        return d


def observed_fraction(folder, n_triangles: int) -> np.ndarray | None:
    """Per truth triangle, the share of its samples any station observed (``ground_truth/observed_*.npy``)."""
    from pathlib import Path

    files = sorted(Path(folder).glob("observed_*.npy"))
    if not files:
        return None
    seen = np.zeros(n_triangles * 3, bool)
    for f in files:
        seen |= np.unpackbits(np.load(f), count=n_triangles * 3).astype(bool)
    return seen.reshape(-1, 3).mean(axis=1)


def _sample_weighted(vertices: np.ndarray, triangles: np.ndarray, weights: np.ndarray, count: int,
                     seed: int) -> np.ndarray:
    keep = weights > 0
    if not keep.any():
        return np.zeros((0, 3))
    t = np.asarray(triangles, dtype=np.int64)[keep]
    v = np.asarray(vertices, dtype=np.float64)
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    p = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1) * weights[keep]
    rng = np.random.default_rng(seed)
    tri = rng.choice(len(t), size=count, p=p / p.sum())
    r1, r2 = rng.random(count), rng.random(count)
    s = np.sqrt(r1)
    return (1 - s)[:, None] * a[tri] + (s * (1 - r2))[:, None] * b[tri] + (s * r2)[:, None] * c[tri]


def evaluate_observed(vertices: np.ndarray, triangles: np.ndarray, measured: np.ndarray,
                      truth_vertices: np.ndarray, truth_triangles: np.ndarray, observed: np.ndarray, *,
                      samples: int = 200_000, threshold_fraction: float = DEFAULT_THRESHOLD_FRACTION,
                      seed: int = 0) -> ObservedReport:
    """Accuracy of the measured part, completeness of the observed part (see :class:`ObservedReport`)."""
    tv = np.asarray(truth_vertices, dtype=np.float64).reshape(-1, 3)
    tt = np.asarray(truth_triangles, dtype=np.int64).reshape(-1, 3)
    diagonal = float(np.linalg.norm(tv.max(axis=0) - tv.min(axis=0)))
    threshold = threshold_fraction * diagonal
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    tri_area = 0.5 * np.linalg.norm(np.cross(tv[tt[:, 1]] - tv[tt[:, 0]], tv[tt[:, 2]] - tv[tt[:, 0]]), axis=1)
    observed_share = float((tri_area * observed).sum() / tri_area.sum())
    measured_t = t[measured]
    synth_t = t[~measured]

    def to_truth(tris: np.ndarray, n: int, s: int) -> np.ndarray | None:
        pts = sample_surface(vertices, tris, n, seed=s)
        return distances_to_mesh(pts, tv, tt) if len(pts) else None

    acc = to_truth(measured_t, samples, seed + 1)
    synth = to_truth(synth_t, max(samples // 10, 1000), seed + 2) if len(synth_t) else None
    truth_pts = _sample_weighted(tv, tt, observed, samples, seed)
    if acc is None or len(truth_pts) == 0:
        return ObservedReport(None, None, 0.0, None, 0.0, 0.0, observed_share,
                              None if synth is None else float(np.median(synth)), threshold, diagonal)
    to_recon = distances_to_mesh(truth_pts, vertices, measured_t)
    precision = float(np.mean(acc <= threshold))
    completeness = float(np.mean(to_recon <= threshold))
    f = f_score(precision, completeness)
    return ObservedReport(float(np.median(acc)), float(np.percentile(acc, 90)), completeness,
                          float(np.median(to_recon)), precision, float(f), observed_share,
                          None if synth is None else float(np.median(synth)), threshold, diagonal)


def genus(vertices: np.ndarray, triangles: np.ndarray) -> int | None:
    """Genus of a closed, edge-manifold triangle mesh, summed over its pieces; None if it has a boundary.

    From the Euler characteristic of each connected piece, ``chi = V - E + F = 2 - 2 g``. (A small
    stand-in until :mod:`scanner.fusion.topology` of the registration work lands.)
    """
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if len(t) == 0:
        return None
    edges = np.sort(np.stack([t, np.roll(t, -1, axis=1)], axis=-1).reshape(-1, 2), axis=1)
    n_v = int(t.max()) + 1
    keys, counts = np.unique(edges[:, 0] * n_v + edges[:, 1], return_counts=True)
    if (counts != 2).any():
        return None
    from scipy import sparse
    from scipy.sparse import csgraph

    used = np.unique(t)
    graph = sparse.coo_matrix((np.ones(len(keys)), (keys // n_v, keys % n_v)), shape=(n_v, n_v))
    _, label = csgraph.connected_components(graph, directed=False)
    total = 0
    for piece in np.unique(label[used]):
        faces = label[t[:, 0]] == piece
        verts = int(np.count_nonzero(label[used] == piece))
        e = int(np.count_nonzero(label[keys // n_v] == piece))
        chi = verts - e + int(faces.sum())
        total += (2 - chi) // 2
    return int(total)
