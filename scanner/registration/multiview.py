"""Multi-view refinement of turntable scans: pairwise ICP and a pose graph.

The poses of turntable views come from the reported platform angles, which can
be off by a few tenths of a degree per view (encoder resolution, backlash).
This module refines them from the data:

1. Each view's valid points are voxel-downsampled (normals kept,
   re-normalised; estimated with open3d and oriented to the sensor only if the
   scan has none) and put into the turntable frame with their *initial* pose.
2. Pairwise ICP (open3d's legacy pipeline, robust Tukey kernel, coarse-to-fine
   over ``max_distances_m``) between sequential views ``(i, i+1)``, the loop closure ``(n-1, 0)`` and, optionally, skip edges
   ``(i, i+2)``. Because the clouds are already in the turntable frame, ICP
   starts at the identity and estimates a small *correction*. The default
   objective is open3d's *symmetric* point-to-plane ICP (Rusinkiewicz 2019,
   both clouds' normals); classic point-to-plane (target normals only) is an
   option. On ray-cast test views the symmetric objective gave half the
   per-edge rotation error of point-to-plane (0.008 vs 0.011 deg rms on
   sequential edges, 0.013 vs 0.029 deg on skip edges) at the same speed.
3. An edge is accepted only with enough overlap (``min_fitness``), enough
   correspondences and a plausible correction (``max_correction_deg`` /
   ``max_correction_m``: a bigger one means ICP left the right basin).
   A rejected edge falls back to the initial relative pose, i.e. an identity
   correction, with a weak information matrix, so that the graph stays
   connected but is not bent by it.
4. Global pose-graph optimisation (open3d, Levenberg-Marquardt). Sequential
   edges are *certain* (``uncertain=False``): they have the largest overlap,
   and form the connected backbone open3d's optimiser expects. The loop closure
   and skip edges are *uncertain*, weighed by the line process of Choi et al.
   (2015): where ICP converged to a wrong but well-fitting alignment, the edge
   disagrees with the chain and is pruned instead of bending the ring. Nodes
   start from the chained accepted sequential edges (bridged by uncertain
   ones where a view was rejected), so the line process mostly judges the
   accumulated drift. Its tolerance is ``line_process_distance_m``.

5. Turntable odometry (``turntable_sigma_deg`` not None): certain edges
   ``(i, i+1)`` and ``(n-1, 0)`` whose measurement is the relative pose of the
   *initial* poses (an identity correction: the nodes are corrections).

Noise model (all information matrices in pose-graph units, 1/rad^2 and 1/m^2,
open3d's order rotation xyz then translation xyz; open3d's residual of an edge
is a small transform in the source node's frame, which here is that view's
initial turntable frame, origin on the axis):

* ICP edge: ``Lambda = (Lambda_pts^-1 + S)^-1``. ``Lambda_pts = sum J^T J /
  sigma^2`` is point-to-plane (``J = [(q x n)^T, n^T]``, see
  :func:`scanner.registration.pairwise_icp.align_pair`), not open3d's point-to-point
  ``get_information_matrix_from_point_clouds``, which would claim that a
  surface of revolution fixes the rotation about its axis; ``sigma`` is the
  edge's point-to-plane RMSE, floored at ``icp_min_residual_m``. ``S`` is a
  systematic floor (``icp_floor_deg``, ``icp_floor_m`` at the overlap's
  centroid, moved to the origin): on the simulated structured-light rig the
  sequential edges erred by ~0.01 deg in tilt and ~0.03 deg about the axis
  (chi-square ~30 instead of 6 per edge without the floor), which the point
  statistics alone cannot know.
* Odometry edge: diagonal, ``turntable_tilt_sigma_deg`` about x and y,
  ``turntable_sigma_deg`` about z (the axis through the origin, so a pure
  angle error has no translation part), ``turntable_sigma_m`` per translation
  axis. Each edge's error is treated as independent; the simulated stage's
  errors are independent per *view*, which makes consecutive edges slightly
  anti-correlated (not modelled).
* Line process: open3d's weight is ``preference * d^2 * mean(Lambda[5, 5])``;
  ``d`` is chosen so that an uncertain edge's confidence falls to 1/4 at a
  residual chi-square of ``line_process_chi2``. Too small a floor makes the ICP
  edges over-confident, and the line process then prunes *correct* loop
  closures, letting the ICP chain's bias accumulate (seen: 0.17 deg median).

The pairwise step lives in :mod:`scanner.registration.pairwise_icp`.

Gauge: the graph is anchored on view 0 (``reference_node=0``), whose pose is
returned unchanged, so the refined poses stay in the turntable frame that view
0's initial pose defines. The refinement is general 6-DoF, not a rotation about
the nominal axis: this also absorbs small errors of the calibrated axis
(tilt, offset), at the price that it does not enforce a perfect circle of
camera centres; a consistent axis error shows up in the per-view corrections.
The odometry edges pull it towards a rotation about the calibrated axis as far
as ``turntable_tilt_sigma_deg`` and ``turntable_sigma_m`` say.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np
import open3d as o3d
from scipy import sparse
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from calibration import frames
from scanner.geometry.range_scan import RangeScan
from scanner.registration.alignment_cache import AlignmentCache
from scanner.registration.pairwise_icp import (
    Estimation,
    PairwiseAlignment,
    RobustKernel,
)
from scanner.threads import kernel_threads

_log = logging.getLogger(__name__)
_reg = o3d.pipelines.registration

EdgeKind = Literal["sequential", "loop_closure", "skip", "tree", "overlap"]
Graph = Literal["ring", "overlap"]
#: Edge kinds that form the certain backbone of the pose graph (never pruned).
CERTAIN: tuple[str, ...] = ("sequential", "tree")


@dataclass(frozen=True, kw_only=True)
class RegistrationOptions:
    """Settings of :func:`register_views` (all lengths in metres).

    Attributes
    ----------
    voxel_m : float
        Voxel size of the downsampling before ICP.
    coarse_voxel_m : float or None
        Voxel of the clouds the first ``coarse_stages`` ICP stages run on (each view's
        downsampled once more, once for all its pairs:
        :func:`scanner.registration.pairwise_icp.coarse_cloud`); the last stage runs
        on ``voxel_m``. Up to half the ICP time, poses within the stages' convergence
        tolerance of those without it, but not the same mesh (see
        :mod:`scanner.registration.pairwise_icp`). None (default): every stage on ``voxel_m``.
    coarse_stages : int
        How many of the first stages run on the coarse clouds (at most all but the last).
    max_distances_m : tuple of float
        Correspondence distances of the coarse-to-fine ICP stages, decreasing;
        the first must exceed the largest expected initial misalignment, the
        last sets the inlier gate for fitness, RMSE and the information matrix.
    max_iterations : int
        ICP iterations per stage.
    estimation : {"symmetric", "point_to_plane"}
        ICP objective: symmetric point-to-plane (both normals) or classic
        point-to-plane (target normals).
    robust_kernel : {"tukey", "huber", "none"}
        Kernel of the ICP residual; its scale is each stage's distance.
    loop_closure : bool
        Add the edge from the last view to the first (a full 360 degree ring).
    skip_edges : bool
        Add edges ``(i, i+2)`` for more rigidity (they bridge a rejected view).
    min_fitness : float
        Minimum fraction of source points with a correspondence at the last
        stage for an edge to be accepted.
    min_correspondences : int
        Minimum number of correspondences for an edge to be accepted.
    max_correction_deg : float or None
        Largest plausible relative rotation correction of an edge; ICP results
        beyond it are rejected (ICP slid along a symmetry or left the right
        basin). None: five times the turntable's relative uncertainty
        (``turntable_sigma_deg``, times sqrt(2) for skip edges), or 3 degrees
        without the turntable prior.
    max_correction_m : float
        Largest plausible relative translation correction at the turntable origin.
    turntable_sigma_deg : float or None
        Standard deviation of the turntable's error in the rotation *between two
        consecutive views* about its axis (positioning error of both moves and
        backlash). Weighs the odometry edges; None leaves them out (pure ICP).
    turntable_tilt_sigma_deg : float
        The same for the two rotations about horizontal axes of the turntable
        frame: how far the real motion deviates from a rotation about the
        calibrated axis (axis calibration error, wobble).
    turntable_sigma_m : float
        The same for the translation of the move, at the turntable origin.
    icp_min_residual_m : float
        Floor of the point-to-plane RMS residual by which an ICP edge's
        information is divided (it cannot be trusted beyond ~0.02 mm).
    icp_floor_deg, icp_floor_m : float
        Systematic error of an ICP edge, independent of its number of points
        (surface distortion of the scans, calibration residuals, normals):
        standard deviation per rotation axis, and per translation axis at the
        centre of the overlap. Added to the edge's covariance; measured on the
        simulated structured-light rig, whose ICP edges were 3-5 times worse
        than their point-to-plane statistics alone claim.
    fallback_weight : float
        Without odometry edges: information of a rejected sequential edge's
        fallback (identity correction), as a fraction of the mean information
        of the accepted edges. With odometry edges no fallback is needed.
    line_process_chi2 : float
        Inconsistency of an uncertain edge with the rest of the graph, as the
        chi-square ``e^T Lambda e`` of its residual, at which its line-process
        confidence falls to 1/4 (with ``preference_loop_closure=1``). A
        consistent edge has about 6.
    edge_prune_threshold : float
        Line-process confidence below which an uncertain edge is pruned.
    preference_loop_closure : float
        open3d's weight of the uncertain edges' line process.
    graph : {"ring", "overlap"}
        Which pairs are aligned. "ring": views in turntable order (sequential,
        loop closure, skip edges). "overlap": any scans, in any order, from
        initial poses that are roughly right (a global registration, a
        hand-held camera's drifting odometry): every pair whose clouds overlap
        by at least ``min_edge_overlap`` at the first ICP distance is an edge;
        the maximum spanning tree of those overlaps is the certain backbone
        ("tree" edges), the others are uncertain ("overlap" edges, judged by the
        line process), so a loop's closure error is spread over the loop.
    min_edge_overlap : float
        See ``graph``: the fraction of the smaller cloud within the geometric mean of the first and
        last ICP distance of the other.
    """

    voxel_m: float = 0.0015
    coarse_voxel_m: float | None = None
    coarse_stages: int = 1
    max_distances_m: tuple[float, ...] = (0.008, 0.004, 0.002)
    max_iterations: int = 30
    estimation: Estimation = "symmetric"
    robust_kernel: RobustKernel = "tukey"
    loop_closure: bool = True
    skip_edges: bool = True
    min_fitness: float = 0.25
    min_correspondences: int = 200
    max_correction_deg: float | None = None
    max_correction_m: float = 0.01
    turntable_sigma_deg: float | None = 0.15
    turntable_tilt_sigma_deg: float = 0.01
    turntable_sigma_m: float = 0.0002
    icp_min_residual_m: float = 2e-5
    icp_floor_deg: float = 0.02
    icp_floor_m: float = 1e-5
    fallback_weight: float = 0.01
    line_process_chi2: float = 1000.0
    edge_prune_threshold: float = 0.25
    preference_loop_closure: float = 1.0
    graph: Graph = "ring"
    min_edge_overlap: float = 0.1

    def __post_init__(self) -> None:
        d = self.max_distances_m
        if not d or any(b > a for a, b in itertools.pairwise(d)) or min(d) <= 0:
            raise ValueError(f"max_distances_m must be positive and non-increasing, got {d}")
        if self.graph not in ("ring", "overlap"):
            raise ValueError(f"graph must be 'ring' or 'overlap', got {self.graph!r}")
        if not 0 < self.min_edge_overlap <= 1:
            raise ValueError(f"min_edge_overlap must be in (0, 1], got {self.min_edge_overlap}")
        if self.voxel_m <= 0:
            raise ValueError(f"voxel_m must be positive, got {self.voxel_m}")
        if self.coarse_voxel_m is not None and not self.coarse_voxel_m > 0:
            raise ValueError(f"coarse_voxel_m must be positive or None, got {self.coarse_voxel_m}")
        if self.coarse_voxel_m is not None and not 1 <= self.coarse_stages < len(d):
            raise ValueError(f"coarse_stages must be from 1 to {len(d) - 1} (all ICP stages but the last, "
                             f"which runs on voxel_m), got {self.coarse_stages}")
        sigmas = {"turntable_tilt_sigma_deg": self.turntable_tilt_sigma_deg,
                  "turntable_sigma_m": self.turntable_sigma_m, "icp_min_residual_m": self.icp_min_residual_m,
                  "line_process_chi2": self.line_process_chi2}
        if self.turntable_sigma_deg is not None:
            sigmas["turntable_sigma_deg"] = self.turntable_sigma_deg
        for name, value in sigmas.items():
            if not value > 0:
                raise ValueError(f"{name} must be positive, got {value}")
        for name in ("icp_floor_deg", "icp_floor_m"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be non-negative, got {getattr(self, name)}")


@dataclass(frozen=True)
class EdgeDiagnostics:
    """The pairwise ICP of one edge; ``source_view`` is aligned to ``target_view``.

    Attributes
    ----------
    source_view, target_view : int
    kind : {"sequential", "loop_closure", "skip", "tree", "overlap"}
    fitness : float
        Fraction of source points with a target point within the last ICP distance.
    inlier_rmse_m : float
        RMS point-to-point distance of those correspondences (open3d's measure).
    plane_rmse_m : float
        RMS point-to-plane distance of the same correspondences.
    correspondences : int
    correction_deg, correction_mm : float
        Size of the relative correction ICP found (rotation angle; translation
        at the turntable origin).
    accepted : bool
        Passed the gates; otherwise the edge fell back to the initial relative pose.
    pruned : bool
        An accepted uncertain edge that the line process discarded.
    """

    source_view: int
    target_view: int
    kind: EdgeKind
    fitness: float
    inlier_rmse_m: float
    plane_rmse_m: float
    correspondences: int
    correction_deg: float
    correction_mm: float
    accepted: bool
    pruned: bool = False


@dataclass(frozen=True)
class ViewCorrection:
    """The change applied to one view's pose, ``refined = correction @ initial``.

    Attributes
    ----------
    view : int
    angle_deg : float
        Rotation angle of the correction.
    about_z_deg : float
        Signed rotation about the turntable's +z (the turntable-angle error).
    translation_mm : float
        Translation of the correction at the turntable origin.
    accepted_edges : int
        Accepted edges touching this view; 0 means its pose rests on fallbacks only.
    """

    view: int
    angle_deg: float
    about_z_deg: float
    translation_mm: float
    accepted_edges: int


@dataclass
class RegistrationResult:
    """Output of :func:`register_views`.

    Attributes
    ----------
    poses : list of (4, 4) arrays
        Refined ``turntable_from_camera`` per view; ``poses[0]`` is view 0's input pose.
    corrections : list of (4, 4) arrays
        ``turntable_refined_from_turntable_initial`` per view.
    edges : list of EdgeDiagnostics
    views : list of ViewCorrection
    timings_s : dict
        Wall-clock seconds of the stages ("downsample", "icp", "graph", "total").
    """

    poses: list[np.ndarray]
    corrections: list[np.ndarray]
    edges: list[EdgeDiagnostics]
    views: list[ViewCorrection]
    timings_s: dict[str, float] = field(default_factory=dict)

    def apply(self, scans: Sequence[RangeScan]) -> list[RangeScan]:
        """The scans with their refined poses (arrays shared, not copied)."""
        if len(scans) != len(self.poses):
            raise ValueError(f"{len(scans)} scans given for {len(self.poses)} refined poses")
        return [s.with_pose(p) for s, p in zip(scans, self.poses)]


def _size_of(transform: np.ndarray) -> tuple[float, float]:
    """(rotation angle in degrees, translation in mm) of a 4x4 transform."""
    return frames.rotation_angle_deg(transform), float(np.linalg.norm(transform[:3, 3]) * 1e3)


def _overlap_edges(clouds: Sequence[o3d.geometry.PointCloud],
                   options: RegistrationOptions) -> list[tuple[int, int, EdgeKind]]:
    """(target, source, kind) for every pair that overlaps: a maximum spanning tree ("tree"), the rest "overlap"."""
    n = len(clouds)
    pts = [np.asarray(c.points) for c in clouds]
    trees = [cKDTree(p) if len(p) else None for p in pts]
    lo = [p.min(axis=0) if len(p) else None for p in pts]
    hi = [p.max(axis=0) if len(p) else None for p in pts]
    reach = float(np.sqrt(options.max_distances_m[0] * options.max_distances_m[-1]))
    found: list[tuple[int, int, float]] = []
    for i in range(n):
        for j in range(i + 1, n):
            if trees[i] is None or trees[j] is None:
                continue
            if (lo[i] > hi[j] + reach).any() or (lo[j] > hi[i] + reach).any():
                continue  # bounding boxes apart
            small, large = (j, i) if len(pts[j]) <= len(pts[i]) else (i, j)
            d, _ = trees[large].query(pts[small], distance_upper_bound=reach)
            overlap = float(np.isfinite(d).mean())
            if overlap >= options.min_edge_overlap:
                found.append((i, j, overlap))
    if not found:
        return []
    weights = sparse.coo_matrix(([-(o + 1e-6) for _, _, o in found], ([i for i, _, _ in found],
                                                                        [j for _, j, _ in found])), shape=(n, n))
    tree = csgraph.minimum_spanning_tree(weights.tocsr()).tocoo()
    backbone = {frozenset((int(a), int(b))) for a, b in zip(tree.row, tree.col)}
    return [(i, j, "tree" if frozenset((i, j)) in backbone else "overlap") for i, j, _ in found]


def _edge_list(n: int, options: RegistrationOptions) -> list[tuple[int, int, EdgeKind]]:
    """(target, source, kind) triples of the turntable ring, each unordered pair once."""
    edges: list[tuple[int, int, EdgeKind]] = [(i, i + 1, "sequential") for i in range(n - 1)]
    if options.loop_closure and n > 2:
        edges.append((n - 1, 0, "loop_closure"))
    if options.skip_edges and n > 3:
        last = n if options.loop_closure else n - 2
        edges += [(i, (i + 2) % n, "skip") for i in range(last)]
    seen: set[frozenset[int]] = set()
    unique = []
    for e in edges:
        key = frozenset(e[:2])
        if key not in seen:
            seen.add(key)
            unique.append(e)
    return unique


def icp_settings(opt: RegistrationOptions) -> dict:
    """The keyword arguments of :func:`scanner.registration.pairwise_icp.align_pair` for ``opt``."""
    return {"max_distances_m": tuple(opt.max_distances_m), "max_iterations": opt.max_iterations,
            "robust_kernel": opt.robust_kernel, "estimation": opt.estimation, "coarse_voxel_m": opt.coarse_voxel_m,
            "coarse_stages": opt.coarse_stages}


def ring_pairs(n: int, view: int, options: RegistrationOptions) -> list[tuple[int, int]]:
    """The (source, target) pairs of :func:`register_views`' ring of ``n`` views that involve ``view``
    and views before it (what can be aligned once views ``0..view`` exist)."""
    return [(src, tgt) for tgt, src, _ in _edge_list(n, options)
            if max(src, tgt) == view or (view == n - 1 and view in (src, tgt))]


def _max_correction_deg(opt: RegistrationOptions, kind: str) -> float:
    if opt.max_correction_deg is not None:
        return opt.max_correction_deg
    if opt.turntable_sigma_deg is None or opt.graph != "ring":
        return 3.0
    return 5.0 * opt.turntable_sigma_deg * (np.sqrt(2.0) if kind == "skip" else 1.0)


def register_views(scans: Sequence[RangeScan], *, options: RegistrationOptions | None = None,
                   cache: AlignmentCache | None = None) -> RegistrationResult:
    """Refine the turntable poses of views around 360 degrees.

    Parameters
    ----------
    scans : sequence of RangeScan
        The views in turntable order; ``turntable_from_camera`` of each is the
        initial estimate (from the reported angle).
    options : RegistrationOptions, optional
        Keyword-only settings. The defaults were tuned on ray-cast objects of
        12-18 cm with 0.05 mm noise seen by a camera 0.45 m away; scale the
        distances with the object and the noise.
    cache : AlignmentCache, optional
        Downsampled views and pairwise alignments computed before (e.g. while a
        session was captured); what it lacks is computed (pairs in parallel) and added.

    Returns
    -------
    RegistrationResult
        Refined poses (view 0 unchanged: the gauge), per-edge diagnostics and
        per-view corrections. With fewer than two views, or no accepted edge,
        the initial poses are returned.
    """
    opt = options or RegistrationOptions()
    n = len(scans)
    t0 = time.perf_counter()
    initial = [np.asarray(s.turntable_from_camera, dtype=float) for s in scans]
    cache = cache if cache is not None else AlignmentCache()
    with ThreadPoolExecutor(kernel_threads()) as pool:     # open3d's downsampling releases the GIL in part
        clouds = list(pool.map(lambda job: cache.cloud(job[0], job[1], voxel_m=opt.voxel_m), enumerate(scans)))
    t1 = time.perf_counter()
    _log.info("registration: %d views downsampled to %s points at %.1f mm in %.2f s", n,
              [len(c.points) for c in clouds], opt.voxel_m * 1e3, t1 - t0)

    results: list[_Edge] = []
    edge_list = _overlap_edges(clouds, opt) if opt.graph == "overlap" else _edge_list(n, opt)
    aligned = cache.align([(src, tgt) for tgt, src, _ in edge_list], clouds, **icp_settings(opt))
    for tgt, src, kind in edge_list:
        a = aligned[(src, tgt)]
        deg, mm = _size_of(a.transformation)
        ok = (a.fitness >= opt.min_fitness and a.correspondences >= opt.min_correspondences
              and deg <= _max_correction_deg(opt, kind) and mm <= opt.max_correction_m * 1e3)
        diag = EdgeDiagnostics(src, tgt, kind, a.fitness, a.inlier_rmse_m, a.plane_rmse_m,
                               a.correspondences, deg, mm, ok)
        (_log.debug if ok else _log.info)(
            "registration: edge %d->%d (%s) fitness %.2f, rmse %.3f mm (plane %.3f mm), %d corr., "
            "correction %.3f deg / %.3f mm: %s", src, tgt, kind, a.fitness, a.inlier_rmse_m * 1e3,
            a.plane_rmse_m * 1e3, a.correspondences, deg, mm,
            "accepted" if ok else "REJECTED, using the initial relative pose")
        results.append(_Edge(tgt, src, a.transformation if ok else np.eye(4), _icp_information(a, opt), diag))
    t2 = time.perf_counter()

    accepted = [r for r in results if r.diag.accepted]
    if len(accepted) < len(results) / 2:
        _log.warning("registration: only %d of %d view pairs aligned plausibly (a nearly symmetric object, "
                     "or too little overlap); the turntable's angles are used where ICP was rejected",
                     len(accepted), len(results))
    corrections = [np.eye(4) for _ in range(n)]
    pruned: set[tuple[int, int]] = set()
    if accepted:
        corrections, pruned = _optimise(n, results, opt)
    t3 = time.perf_counter()

    edges = [dataclasses.replace(r.diag, pruned=(r.source, r.target) in pruned) for r in results]
    views = []
    for i, c in enumerate(corrections):
        deg, mm = _size_of(c)
        z = float(np.rad2deg(np.arctan2(c[1, 0] - c[0, 1], c[0, 0] + c[1, 1])))
        touching = sum(e.accepted and not e.pruned and i in (e.source_view, e.target_view) for e in edges)
        views.append(ViewCorrection(i, deg, z, mm, touching))
    poses = [initial[i].copy() if i == 0 else corrections[i] @ initial[i] for i in range(n)]
    timings = {"downsample": t1 - t0, "icp": t2 - t1, "graph": t3 - t2, "total": t3 - t0}
    _log.info("registration: %d/%d edges accepted, %d pruned; largest correction %.3f deg / %.3f mm; "
              "%.2f s (%.2f s per view)", len(accepted), len(results), len(pruned),
              max((v.angle_deg for v in views), default=0.0),
              max((v.translation_mm for v in views), default=0.0), t3 - t0, (t3 - t0) / max(n, 1))
    return RegistrationResult(poses, corrections, edges, views, timings)


class _Edge(NamedTuple):
    target: int
    source: int
    transformation: np.ndarray  # turntable_initial_target_from_turntable_initial_source
    information: np.ndarray
    diag: EdgeDiagnostics


def _initial_corrections(n: int, edges: list[_Edge]) -> list[np.ndarray]:
    """Node start values by propagation from view 0 along the most trusted edges.

    Accepted sequential edges first, then accepted loop-closure/skip edges
    (to bridge a rejected view), then rejected sequential edges (identity
    correction); after every bridge the sequential edges are tried again. The
    uncertain edges are thus mostly judged against the sequential chain.
    """
    levels = [[e for e in edges if e.diag.accepted and e.diag.kind in CERTAIN],
              [e for e in edges if e.diag.accepted and e.diag.kind not in CERTAIN],
              [e for e in edges if e.diag.kind in CERTAIN]]
    poses: dict[int, np.ndarray] = {0: np.eye(4)}
    while len(poses) < n:
        for level in levels:
            grown = False
            for e in level:  # C_source = C_target @ target_from_source
                if e.target in poses and e.source not in poses:
                    poses[e.source] = poses[e.target] @ e.transformation
                    grown = True
                elif e.source in poses and e.target not in poses:
                    poses[e.target] = poses[e.source] @ frames.invert(e.transformation)
                    grown = True
            if grown:
                break
        else:
            break  # nothing reachable any more (not for a connected ring)
    return [poses.get(i, np.eye(4)) for i in range(n)]


def _icp_information(a: PairwiseAlignment, opt: RegistrationOptions) -> np.ndarray:
    """Information of an ICP edge in pose-graph units (1/rad^2, 1/m^2), about the turntable origin.

    ``(Lambda_pts^-1 + A F A^T)^-1``: ``Lambda_pts`` is the point-to-plane
    ``sum J^T J`` divided by the residual variance, ``F`` the systematic floor
    (``icp_floor_deg`` per rotation axis, ``icp_floor_m`` per translation axis)
    at the overlap's centroid ``c``, moved to the origin by ``A = [[I, 0], [[c]x, I]]``
    (a rotation ``omega`` about ``c`` is ``omega`` about the origin plus a
    translation ``c x omega``). Computed as ``Lambda (I + S Lambda)^-1``, which
    is fine where ``Lambda`` is singular (a perfect surface of revolution).
    """
    sigma = max(a.plane_rmse_m, opt.icp_min_residual_m)
    info = a.information / sigma**2
    c = np.asarray(a.centroid, dtype=float)
    move = np.eye(6)
    move[3:, :3] = [[0, -c[2], c[1]], [c[2], 0, -c[0]], [-c[1], c[0], 0]]
    floor = np.diag([np.deg2rad(opt.icp_floor_deg) ** 2] * 3 + [opt.icp_floor_m**2] * 3)
    cov_sys = move @ floor @ move.T
    out = np.linalg.solve(np.eye(6) + info @ cov_sys, info).T
    return 0.5 * (out + out.T)


def _odometry_information(opt: RegistrationOptions) -> np.ndarray:
    """Information of a turntable (odometry) edge, in open3d's order (rotation xyz, translation xyz).

    The pose-graph residual of an edge is a small transform in the source
    node's frame, the turntable frame of that view's initial pose (the nodes
    are corrections ``turntable_refined_from_turntable_initial``, all close to
    the identity): its rotation is about axes through the turntable origin,
    which lies on the axis, so a turntable-angle error is the pure rotation
    ``(0, 0, omega_z, 0, 0, 0)`` and the information is diagonal.
    """
    tilt, about_z = np.deg2rad(opt.turntable_tilt_sigma_deg), np.deg2rad(opt.turntable_sigma_deg)
    return np.diag(1.0 / np.array([tilt, tilt, about_z, *[opt.turntable_sigma_m] * 3]) ** 2)


def _optimise(n: int, edges: list[_Edge],
              opt: RegistrationOptions) -> tuple[list[np.ndarray], set[tuple[int, int]]]:
    """Pose graph over the corrections ``turntable_refined_from_turntable_initial``.

    Returns the corrections and the (source, target) pairs of pruned edges.
    """
    graph = _reg.PoseGraph()
    for c in _initial_corrections(n, edges):
        graph.nodes.append(_reg.PoseGraphNode(c))
    odometry = opt.turntable_sigma_deg is not None and opt.graph == "ring"
    if odometry:
        # The reported angles' relative poses: an identity correction between consecutive views.
        info = _odometry_information(opt)
        pairs = [(i + 1, i) for i in range(n - 1)] + ([(0, n - 1)] if n > 2 else [])
        for src, tgt in pairs:
            graph.edges.append(_reg.PoseGraphEdge(src, tgt, np.eye(4), info, uncertain=False))
    mean_info = np.mean([e.information for e in edges if e.diag.accepted], axis=0)
    for e in edges:
        uncertain = e.diag.kind not in CERTAIN
        info = e.information
        if not e.diag.accepted:
            if uncertain or odometry:
                continue  # the odometry or sequential fallbacks keep the graph connected
            info = opt.fallback_weight * mean_info
        graph.edges.append(_reg.PoseGraphEdge(e.source, e.target, e.transformation, info, uncertain=uncertain))
    # open3d's line-process weight is preference * distance^2 * (mean information[5, 5] over all
    # edges); choose the distance so that it is preference * line_process_chi2.
    mean_55 = float(np.mean([np.asarray(e.information)[5, 5] for e in graph.edges]))
    goo = _reg.GlobalOptimizationOption(max_correspondence_distance=float(np.sqrt(opt.line_process_chi2 / mean_55)),
                                        edge_prune_threshold=opt.edge_prune_threshold,
                                        preference_loop_closure=opt.preference_loop_closure,
                                        reference_node=0)
    kept_before = {(e.source_node_id, e.target_node_id) for e in graph.edges if e.uncertain}
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        _reg.global_optimization(graph, _reg.GlobalOptimizationLevenbergMarquardt(),
                                 _reg.GlobalOptimizationConvergenceCriteria(), goo)
    # Only uncertain edges can be pruned, and no two of them join the same pair of views.
    kept_after = {(e.source_node_id, e.target_node_id) for e in graph.edges if e.uncertain}
    anchor = frames.invert(np.asarray(graph.nodes[0].pose))  # identity up to round-off
    return [anchor @ np.asarray(nd.pose) for nd in graph.nodes], kept_before - kept_after
