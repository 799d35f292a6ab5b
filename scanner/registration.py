"""Multi-view refinement of turntable scans: pairwise ICP and a pose graph.

The poses of turntable views come from the reported platform angles, which can
be off by a few tenths of a degree per view (encoder resolution, backlash).
This module refines them from the data:

1. Each view's valid points are put into the turntable frame with their
   *initial* pose and voxel-downsampled (normals kept, re-normalised; estimated
   with open3d and oriented to the sensor only if the scan has none).
2. Pairwise point-to-plane ICP (open3d's legacy pipeline, robust Tukey kernel,
   coarse-to-fine over ``max_distances_m``) between sequential views
   ``(i, i+1)``, the loop closure ``(n-1, 0)`` and, optionally, skip edges
   ``(i, i+2)``. Because the clouds are already in the turntable frame, ICP
   starts at the identity and estimates a small *correction*.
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
   start from the chained sequential edges, so the line process judges only
   the accumulated drift.

Gauge: the graph is anchored on view 0 (``reference_node=0``), whose pose is
returned unchanged, so the refined poses stay in the turntable frame that view
0's initial pose defines. The refinement is general 6-DoF, not a rotation about
the nominal axis: this also absorbs small errors of the calibrated axis
(tilt, offset), at the price that it does not enforce a perfect circle of
camera centres; a consistent axis error shows up in the per-view corrections.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from typing import Literal, Sequence

import numpy as np
import open3d as o3d

from calibration import frames
from scanner.range_scan import RangeScan

_log = logging.getLogger(__name__)
_reg = o3d.pipelines.registration

EdgeKind = Literal["sequential", "loop_closure", "skip"]


@dataclass(frozen=True, kw_only=True)
class RegistrationOptions:
    """Settings of :func:`register_views` (all lengths in metres).

    Attributes
    ----------
    voxel_m : float
        Voxel size of the downsampling before ICP.
    max_distances_m : tuple of float
        Correspondence distances of the coarse-to-fine ICP stages, decreasing;
        the first must exceed the largest expected initial misalignment, the
        last sets the inlier gate for fitness, RMSE and the information matrix.
    max_iterations : int
        ICP iterations per stage.
    robust_kernel : {"tukey", "huber", "none"}
        Kernel of the point-to-plane residual; its scale is each stage's distance.
    loop_closure : bool
        Add the edge from the last view to the first (a full 360 degree ring).
    skip_edges : bool
        Add edges ``(i, i+2)`` for more rigidity (they bridge a rejected view).
    min_fitness : float
        Minimum fraction of source points with a correspondence at the last
        stage for an edge to be accepted.
    min_correspondences : int
        Minimum number of correspondences for an edge to be accepted.
    max_correction_deg, max_correction_m : float
        Largest plausible relative correction (rotation, translation at the
        turntable origin) of an edge; ICP results beyond it are rejected.
    fallback_weight : float
        Information of a rejected edge's fallback (identity correction), as a
        fraction of the mean information of the accepted edges.
    edge_prune_threshold : float
        Line-process confidence below which an uncertain edge is pruned.
    preference_loop_closure : float
        open3d's weight of the uncertain edges' line process.
    """

    voxel_m: float = 0.0015
    max_distances_m: tuple[float, ...] = (0.008, 0.004, 0.002)
    max_iterations: int = 30
    robust_kernel: Literal["tukey", "huber", "none"] = "tukey"
    loop_closure: bool = True
    skip_edges: bool = True
    min_fitness: float = 0.25
    min_correspondences: int = 200
    max_correction_deg: float = 3.0
    max_correction_m: float = 0.01
    fallback_weight: float = 0.01
    edge_prune_threshold: float = 0.25
    preference_loop_closure: float = 1.0

    def __post_init__(self) -> None:
        d = self.max_distances_m
        if not d or any(b > a for a, b in zip(d, d[1:])) or min(d) <= 0:
            raise ValueError(f"max_distances_m must be positive and non-increasing, got {d}")
        if self.voxel_m <= 0:
            raise ValueError(f"voxel_m must be positive, got {self.voxel_m}")


@dataclass(frozen=True)
class EdgeDiagnostics:
    """The pairwise ICP of one edge; ``source_view`` is aligned to ``target_view``.

    Attributes
    ----------
    source_view, target_view : int
    kind : {"sequential", "loop_closure", "skip"}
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


def _downsample(scan: RangeScan, options: RegistrationOptions) -> o3d.geometry.PointCloud:
    """The scan's valid points and normals in the turntable frame (initial pose), downsampled."""
    pts, nrm, _ = scan.world_points()
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    have_normals = nrm.size > 0 and np.isfinite(nrm).all() and (np.abs(nrm).sum(axis=1) > 0).all()
    if have_normals:
        pcd.normals = o3d.utility.Vector3dVector(nrm)
    pcd = pcd.voxel_down_sample(options.voxel_m)
    if have_normals:
        n = np.asarray(pcd.normals)
        pcd.normals = o3d.utility.Vector3dVector(n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12))
    elif len(pcd.points) > 0:
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * options.voxel_m, max_nn=30))
        pcd.orient_normals_towards_camera_location(scan.turntable_from_camera[:3, 3])
    return pcd


def _kernel(options: RegistrationOptions, scale_m: float):
    if options.robust_kernel == "tukey":
        return _reg.TukeyLoss(k=scale_m)
    if options.robust_kernel == "huber":
        return _reg.HuberLoss(k=scale_m)
    return _reg.L2Loss()


def _pairwise(source: o3d.geometry.PointCloud, target: o3d.geometry.PointCloud,
              options: RegistrationOptions) -> tuple[np.ndarray, float, float, float, int, np.ndarray]:
    """Coarse-to-fine point-to-plane ICP from the identity.

    Returns the transformation ``target_from_source``, fitness, point-to-point
    and point-to-plane inlier RMSE (m), the number of correspondences and the
    6x6 information matrix at the last stage.
    """
    if len(source.points) == 0 or len(target.points) == 0:
        return np.eye(4), 0.0, 0.0, 0.0, 0, np.zeros((6, 6))
    t = np.eye(4)
    criteria = _reg.ICPConvergenceCriteria(relative_fitness=1e-7, relative_rmse=1e-7,
                                           max_iteration=options.max_iterations)
    for d in options.max_distances_m:
        est = _reg.TransformationEstimationPointToPlane(_kernel(options, d))
        res = _reg.registration_icp(source, target, d, t, est, criteria)
        t = np.asarray(res.transformation)
    d = options.max_distances_m[-1]
    # open3d reports fitness and correspondences of the state *before* its last
    # update; re-evaluate at the final transformation.
    res = _reg.evaluate_registration(source, target, d, t)
    corr = np.asarray(res.correspondence_set)
    if len(corr) == 0:
        return t, 0.0, 0.0, 0.0, 0, np.zeros((6, 6))
    p = frames.apply(t, np.asarray(source.points)[corr[:, 0]])
    q = np.asarray(target.points)[corr[:, 1]]
    n = np.asarray(target.normals)[corr[:, 1]]
    plane_rmse = float(np.sqrt(np.mean(np.einsum("ij,ij->i", p - q, n) ** 2)))
    info = _reg.get_information_matrix_from_point_clouds(source, target, d, t)
    return t, float(res.fitness), float(res.inlier_rmse), plane_rmse, len(corr), np.asarray(info)


def _edge_list(n: int, options: RegistrationOptions) -> list[tuple[int, int, EdgeKind]]:
    """(target, source, kind) triples, each unordered pair once."""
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


def register_views(scans: Sequence[RangeScan], *,
                   options: RegistrationOptions | None = None) -> RegistrationResult:
    """Refine the turntable poses of views around 360 degrees.

    Parameters
    ----------
    scans : sequence of RangeScan
        The views in turntable order; ``turntable_from_camera`` of each is the
        initial estimate (from the reported angle).
    options : RegistrationOptions, optional
        Keyword-only settings; defaults suit objects of 5-30 cm at ~0.1 mm noise.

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
    clouds = [_downsample(s, opt) for s in scans]
    t1 = time.perf_counter()
    _log.info("registration: %d views downsampled to %s points at %.1f mm in %.2f s", n,
              [len(c.points) for c in clouds], opt.voxel_m * 1e3, t1 - t0)

    results = []  # (target, source, kind, transformation, info, diagnostics)
    for tgt, src, kind in _edge_list(n, opt):
        t, fit, rmse, prmse, ncorr, info = _pairwise(clouds[src], clouds[tgt], opt)
        deg, mm = _size_of(t)
        ok = (fit >= opt.min_fitness and ncorr >= opt.min_correspondences
              and deg <= opt.max_correction_deg and mm <= opt.max_correction_m * 1e3)
        diag = EdgeDiagnostics(src, tgt, kind, fit, rmse, prmse, ncorr, deg, mm, ok)
        (_log.debug if ok else _log.warning)(
            "registration: edge %d->%d (%s) fitness %.2f, rmse %.3f mm (plane %.3f mm), %d corr., "
            "correction %.3f deg / %.3f mm: %s", src, tgt, kind, fit, rmse * 1e3, prmse * 1e3, ncorr,
            deg, mm, "accepted" if ok else "REJECTED, using the initial relative pose")
        results.append((tgt, src, kind, t if ok else np.eye(4), info, diag))
    t2 = time.perf_counter()

    accepted = [r for r in results if r[5].accepted]
    corrections = [np.eye(4) for _ in range(n)]
    pruned: set[tuple[int, int]] = set()
    if accepted:
        corrections, pruned = _optimise(n, results, opt)
    t3 = time.perf_counter()

    edges = [_replace_pruned(r[5], (r[1], r[0]) in pruned) for r in results]
    views = []
    for i, c in enumerate(corrections):
        deg, mm = _size_of(c)
        z = float(np.rad2deg(np.arctan2(c[1, 0] - c[0, 1], c[0, 0] + c[1, 1])))
        touching = sum(e.accepted and not e.pruned and i in (e.source_view, e.target_view) for e in edges)
        views.append(ViewCorrection(i, deg, z, mm, touching))
    poses = [initial[0].copy()] + [corrections[i] @ initial[i] for i in range(1, n)]
    timings = {"downsample": t1 - t0, "icp": t2 - t1, "graph": t3 - t2, "total": t3 - t0}
    _log.info("registration: %d/%d edges accepted, %d pruned; largest correction %.3f deg / %.3f mm; "
              "%.2f s (%.2f s per view)", len(accepted), len(results), len(pruned),
              max((v.angle_deg for v in views), default=0.0),
              max((v.translation_mm for v in views), default=0.0), t3 - t0, (t3 - t0) / max(n, 1))
    return RegistrationResult(poses, corrections, edges, views, timings)


def _replace_pruned(diag: EdgeDiagnostics, pruned: bool) -> EdgeDiagnostics:
    if not pruned:
        return diag
    return EdgeDiagnostics(**{**diag.__dict__, "pruned": True})


def _optimise(n: int, results: list, opt: RegistrationOptions) -> tuple[list[np.ndarray], set[tuple[int, int]]]:
    """Pose graph over the corrections; node pose = turntable_refined_from_turntable_initial."""
    mean_info = np.mean([r[4] for r in results if r[5].accepted], axis=0)
    graph = _reg.PoseGraph()
    # Start from the chain of sequential edges: node i+1 = node i @ (i_from_i+1).
    pose = np.eye(4)
    chain = {(r[0], r[1]): r[3] for r in results if r[2] == "sequential"}
    for i in range(n):
        if i > 0:
            pose = pose @ chain[(i - 1, i)]
        graph.nodes.append(_reg.PoseGraphNode(pose.copy()))
    for tgt, src, kind, t, info, diag in results:
        uncertain = kind != "sequential"
        if not diag.accepted:
            if uncertain:
                continue  # sequential fallbacks already keep the graph connected
            info = opt.fallback_weight * mean_info
        graph.edges.append(_reg.PoseGraphEdge(src, tgt, t, info, uncertain=uncertain))
    goo = _reg.GlobalOptimizationOption(max_correspondence_distance=opt.max_distances_m[-1],
                                        edge_prune_threshold=opt.edge_prune_threshold,
                                        preference_loop_closure=opt.preference_loop_closure,
                                        reference_node=0)
    kept_before = {(e.source_node_id, e.target_node_id) for e in graph.edges}
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        _reg.global_optimization(graph, _reg.GlobalOptimizationLevenbergMarquardt(),
                                 _reg.GlobalOptimizationConvergenceCriteria(), goo)
    kept_after = {(e.source_node_id, e.target_node_id) for e in graph.edges}
    anchor = np.linalg.inv(np.asarray(graph.nodes[0].pose))  # exactly identity up to round-off
    return [anchor @ np.asarray(nd.pose) for nd in graph.nodes], kept_before - kept_after
