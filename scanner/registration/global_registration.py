"""Global registration: poses of range scans that come with none, from their shapes alone.

1. **Features.** Each scan is voxel-downsampled (``voxel_m``, about 1% of the
   object), given normals (the scan's own, else estimated and oriented to its
   sensor) and FPFH descriptors (Rusu et al. 2009; Open3D), radius
   ``feature_radius_factor`` voxels.
2. **Candidate pairs.** With up to ``all_pairs_up_to`` scans every pair is
   tried; beyond, each scan's ``candidates_per_scan`` most similar partners
   (cosine similarity of the scans' mean FPFH histograms, a cheap global
   descriptor) are, so 50 scans cost ~50 x k pair alignments, not 1225.
3. **Pair alignment.** Fast global registration (Zhou et al. 2016, Open3D's
   FGR on mutual feature matches) or RANSAC on feature matches, then
   point-to-plane ICP with a Tukey kernel from that start.
4. **Verification.** The aligned pair's *overlap* is the fraction of the
   smaller scan's points within ``overlap_distance_factor`` voxels of the
   other (tight: a wrong alignment of two partly similar surfaces leaves
   distances spread up to the ICP gate, a right one concentrates them near the
   noise). Measured on Stanford's dragon scans at 2.5 mm voxels: right pairs
   0.33-0.81 at half a voxel, wrong ones 0.01-0.11. A pair is accepted with
   overlap >= ``min_overlap``.
5. **A spanning set.** The maximum spanning tree of the accepted pairs (weight
   = overlap) joins the scans through their most reliable alignments; the
   poses follow by chaining along it from the largest component's first scan.
   Scans in no component with it overlap nothing reliably: they are named and
   left out (:attr:`GlobalRegistration.left_out`), not forced in. (When only
   the most similar pairs were tried and the accepted pairs fall into several
   groups, more pairs between the groups are tried first.)

The poses are then refined by multiway ICP and a pose graph
(:func:`scanner.registration.multiview.register_views` with
``graph="overlap"``), which also spreads the loop-closure error.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import open3d as o3d
from scipy import sparse
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from calibration import frames
from scanner.geometry.range_scan import RangeScan
from scanner.registration.pairwise_icp import downsample_scan

_log = logging.getLogger(__name__)
_reg = o3d.pipelines.registration

Matcher = Literal["fgr", "ransac"]


@dataclass(frozen=True, kw_only=True)
class GlobalOptions:
    """Settings of :func:`register_globally` (lengths in metres).

    Attributes
    ----------
    voxel_m : float or None
        Downsampling voxel for features; None: 1% of the largest scan's bounding-box diagonal.
    feature_radius_factor, normal_radius_factor : float
        FPFH and normal-estimation radii, in voxels.
    matcher : {"fgr", "ransac"}
    ransac_iterations : int
    icp_distance_factor : float
        ICP correspondence gate after the feature match, in voxels.
    overlap_distance_factor : float
        Distance within which a point counts as overlapping, in voxels.
    min_overlap : float
        Fraction of the smaller scan that must overlap for a pair to be accepted.
    all_pairs_up_to : int
        Up to this many scans every pair is tried.
    candidates_per_scan : int
        Beyond it, partners tried per scan (most similar by mean FPFH).
    seed : int
        Seeds RANSAC (FGR is deterministic).
    """

    voxel_m: float | None = None
    feature_radius_factor: float = 6.0
    normal_radius_factor: float = 2.5
    matcher: Matcher = "fgr"
    ransac_iterations: int = 100_000
    icp_distance_factor: float = 2.0
    overlap_distance_factor: float = 0.5
    min_overlap: float = 0.25
    all_pairs_up_to: int = 16
    candidates_per_scan: int = 6
    seed: int = 0

    def __post_init__(self) -> None:
        if self.voxel_m is not None and not self.voxel_m > 0:
            raise ValueError(f"voxel_m must be positive, got {self.voxel_m}")
        if not 0 < self.min_overlap <= 1:
            raise ValueError(f"min_overlap must be in (0, 1], got {self.min_overlap}")
        if self.matcher not in ("fgr", "ransac"):
            raise ValueError(f"matcher must be 'fgr' or 'ransac', got {self.matcher!r}")


@dataclass(frozen=True)
class PairAlignment:
    """One tried pair: ``target_from_source`` maps scan ``source``'s points onto scan ``target``'s.

    Attributes
    ----------
    source, target : int
    transformation : (4, 4) array
        Between the scans' *input* frames (their ``turntable_from_camera`` applied).
    overlap : float
        Fraction of the smaller scan within the overlap distance of the other, after alignment.
    residual_m : float
        Median distance of those overlapping points.
    accepted : bool
    in_tree : bool
        One of the spanning set's pairs that the poses were chained along.
    reason : str
        Why it was accepted or not.
    """

    source: int
    target: int
    transformation: np.ndarray
    overlap: float
    residual_m: float
    accepted: bool
    in_tree: bool = False
    reason: str = ""

    def to_dict(self) -> dict:
        return {"source": self.source, "target": self.target, "overlap": round(self.overlap, 4),
                "residual_mm": round(self.residual_m * 1e3, 4), "accepted": self.accepted,
                "in_tree": self.in_tree, "reason": self.reason,
                "target_from_source": np.asarray(self.transformation).round(9).tolist()}


@dataclass
class GlobalRegistration:
    """Result of :func:`register_globally`.

    Attributes
    ----------
    poses : list of (4, 4) arrays or None
        Per scan, ``world_from_camera`` (the world is the root scan's frame); None for a scan left out.
    root : int
        The scan whose frame is the world (pose = its input pose).
    pairs : list of PairAlignment
    left_out : list of int
        Scans joined to the root by no accepted pair.
    voxel_m : float
    timings_s : dict
    """

    poses: list[np.ndarray | None]
    root: int
    pairs: list[PairAlignment]
    left_out: list[int]
    voxel_m: float
    timings_s: dict[str, float] = field(default_factory=dict)


def auto_voxel_m(scans: Sequence[RangeScan], fraction: float = 0.01) -> float:
    """``fraction`` of the largest scan's bounding-box diagonal (in its own frame)."""
    diag = 0.0
    for s in scans:
        p = s.points[s.valid]
        if len(p):
            diag = max(diag, float(np.linalg.norm(p.max(axis=0) - p.min(axis=0))))
    if diag == 0:
        raise ValueError("the scans have no points")
    return fraction * diag


def _features(scan: RangeScan, voxel_m: float, opt: GlobalOptions):
    pcd = downsample_scan(scan, voxel_m=voxel_m)
    if len(pcd.points) >= 3 and not pcd.has_normals():
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=opt.normal_radius_factor * voxel_m,
                                                                  max_nn=30))
    feature = _reg.compute_fpfh_feature(
        pcd, o3d.geometry.KDTreeSearchParamHybrid(radius=opt.feature_radius_factor * voxel_m, max_nn=100))
    return pcd, feature


def _mean_descriptors(features: list) -> np.ndarray:
    """Each scan's mean FPFH histogram, unit length: a cheap global descriptor."""
    desc = np.stack([np.asarray(f.data).mean(axis=1) for f in features])
    return desc / np.maximum(np.linalg.norm(desc, axis=1, keepdims=True), 1e-12)


def _spanning_tree(n: int, accepted: list[PairAlignment]) -> set[frozenset[int]]:
    """The maximum-overlap spanning forest of the accepted pairs."""
    if not accepted:
        return set()
    weights = sparse.coo_matrix(([-(p.overlap + 1e-6) for p in accepted],
                                 ([p.source for p in accepted], [p.target for p in accepted])), shape=(n, n))
    tree = csgraph.minimum_spanning_tree(weights.tocsr()).tocoo()
    return {frozenset((int(a), int(b))) for a, b in zip(tree.row, tree.col)}


def _components(n: int, pairs: list[PairAlignment]) -> tuple[np.ndarray, int]:
    """Each scan's group (joined by accepted pairs) and the largest group's label."""
    acc = [p for p in pairs if p.accepted]
    graph = sparse.coo_matrix((np.ones(len(acc)), ([p.source for p in acc], [p.target for p in acc])), shape=(n, n))
    _, label = csgraph.connected_components(graph, directed=False)
    return label, int(np.argmax(np.bincount(label))) if n else 0


def _candidate_pairs(features: list, opt: GlobalOptions) -> list[tuple[int, int]]:
    n = len(features)
    everything = [(i, j) for i in range(n) for j in range(i + 1, n)]
    if n <= opt.all_pairs_up_to:
        return everything
    desc = _mean_descriptors(features)
    sim = desc @ desc.T
    np.fill_diagonal(sim, -np.inf)
    chosen: set[tuple[int, int]] = set()
    for i in range(n):
        for j in np.argsort(-sim[i])[: opt.candidates_per_scan]:
            chosen.add((min(i, int(j)), max(i, int(j))))
    return sorted(chosen)


def _overlap(source, target, transformation: np.ndarray, distance_m: float) -> tuple[float, float]:
    """Overlap fraction of the smaller cloud after alignment, and the median distance of the overlap."""
    s = np.asarray(source.points) @ transformation[:3, :3].T + transformation[:3, 3]
    t = np.asarray(target.points)
    small, large = (s, t) if len(s) <= len(t) else (t, s)
    if len(small) == 0:
        return 0.0, float("inf")
    d, _ = cKDTree(large).query(small, distance_upper_bound=distance_m)
    near = np.isfinite(d)
    return float(near.mean()), float(np.median(d[near])) if near.any() else float("inf")


def align_pair_globally(source, target, source_features, target_features, *, voxel_m: float,
                        options: GlobalOptions = GlobalOptions()) -> tuple[np.ndarray, float, float]:
    """Feature match then ICP of two downsampled clouds; (target_from_source, overlap, residual_m)."""
    opt = options
    if opt.matcher == "fgr":
        match = _reg.registration_fgr_based_on_feature_matching(
            source, target, source_features, target_features,
            _reg.FastGlobalRegistrationOption(maximum_correspondence_distance=1.5 * voxel_m, iteration_number=64,
                                              maximum_tuple_count=1000))
    else:
        o3d.utility.random.seed(opt.seed)
        match = _reg.registration_ransac_based_on_feature_matching(
            source, target, source_features, target_features, True, 1.5 * voxel_m,
            _reg.TransformationEstimationPointToPoint(False), 3,
            [_reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), _reg.CorrespondenceCheckerBasedOnDistance(1.5 * voxel_m)],
            _reg.RANSACConvergenceCriteria(opt.ransac_iterations, 0.999))
    gate = opt.icp_distance_factor * voxel_m
    icp = _reg.registration_icp(source, target, gate, match.transformation,
                                _reg.TransformationEstimationPointToPlane(_reg.TukeyLoss(k=gate)),
                                _reg.ICPConvergenceCriteria(max_iteration=50))
    t = np.asarray(icp.transformation)
    overlap, residual = _overlap(source, target, t, opt.overlap_distance_factor * voxel_m)
    return t, overlap, residual


def register_globally(scans: Sequence[RangeScan], *, options: GlobalOptions | None = None,
                      names: Sequence[str] | None = None) -> GlobalRegistration:
    """Poses for scans without any, from pairwise feature matching and a spanning tree.

    Parameters
    ----------
    scans : sequence of RangeScan
        Their ``turntable_from_camera`` is taken as the frame each scan's points
        are given in (identity for a scan with no pose); the result maps each
        into the root scan's frame.
    options : GlobalOptions, optional
    names : sequence of str, optional
        Scan names for the log and messages.

    Returns
    -------
    GlobalRegistration
    """
    opt = options or GlobalOptions()
    n = len(scans)
    names = list(names) if names is not None else [f"scan {i}" for i in range(n)]
    t0 = time.perf_counter()
    voxel = opt.voxel_m or auto_voxel_m(scans)
    feats = [_features(s, voxel, opt) for s in scans]
    t1 = time.perf_counter()
    pairs: list[PairAlignment] = []

    def attempt(candidates) -> None:
        for i, j in candidates:
            (pi, fi), (pj, fj) = feats[i], feats[j]
            if min(len(pi.points), len(pj.points)) < 10:
                pairs.append(PairAlignment(j, i, np.eye(4), 0.0, float("inf"), False, reason="too few points"))
                continue
            t, overlap, residual = align_pair_globally(pj, pi, fj, fi, voxel_m=voxel, options=opt)
            ok = overlap >= opt.min_overlap
            reason = (f"overlap {overlap:.2f} >= {opt.min_overlap:.2f}" if ok
                      else f"overlap {overlap:.2f} < {opt.min_overlap:.2f} (no reliable alignment)")
            _log.info("global registration: %s -> %s: overlap %.2f, residual %.2f mm: %s", names[j], names[i],
                      overlap, residual * 1e3, "accepted" if ok else "rejected")
            pairs.append(PairAlignment(j, i, t, overlap, residual, ok, reason=reason))

    attempt(_candidate_pairs([f for _, f in feats], opt))
    label, main = _components(n, pairs)
    if n > opt.all_pairs_up_to and (label != main).any():
        # Only the most similar pairs were tried: join the other groups to the main one by trying
        # more pairs between them, most similar first.
        tried = {frozenset((p.source, p.target)) for p in pairs}
        desc = _mean_descriptors([f for _, f in feats])
        extra = [(min(i, j), max(i, j)) for i in np.flatnonzero(label != main) for j in np.flatnonzero(label == main)
                 if frozenset((int(i), int(j))) not in tried]
        extra.sort(key=lambda ij: -float(desc[ij[0]] @ desc[ij[1]]))
        attempt([(int(i), int(j)) for i, j in extra[: 2 * opt.candidates_per_scan * int((label != main).sum())]])
        label, main = _components(n, pairs)
    t2 = time.perf_counter()

    accepted = [p for p in pairs if p.accepted]
    tree_pairs = _spanning_tree(n, accepted)
    root = int(np.flatnonzero(label == main)[0]) if n else 0
    by_pair = {frozenset((p.source, p.target)): p for p in accepted}
    poses: list[np.ndarray | None] = [None] * n
    poses[root] = np.asarray(scans[root].turntable_from_camera, float).copy()
    # Chain along the tree: world_from_source = world_from_target @ target_from_source (input frames).
    frontier = [root]
    while frontier:
        here = frontier.pop()
        for key in tree_pairs:
            if here not in key:
                continue
            other = next(iter(key - {here}))
            if poses[other] is not None:
                continue
            p = by_pair[key]
            # ``transformation`` maps the source's input frame onto the target's input frame.
            in_src = np.asarray(scans[p.source].turntable_from_camera, float)
            in_tgt = np.asarray(scans[p.target].turntable_from_camera, float)
            target_from_source = frames.invert(in_tgt) @ p.transformation @ in_src  # camera frames
            if other == p.source:
                poses[other] = poses[here] @ target_from_source
            else:
                poses[other] = poses[here] @ frames.invert(target_from_source)
            frontier.append(other)
    pairs = [PairAlignment(p.source, p.target, p.transformation, p.overlap, p.residual_m, p.accepted,
                           frozenset((p.source, p.target)) in tree_pairs, p.reason) for p in pairs]
    left_out = [i for i in range(n) if poses[i] is None]
    for i in left_out:
        group = [names[k] for k in np.flatnonzero(label == label[i]) if k != i]
        if group:
            _log.warning("global registration: %s overlaps only %s, which no reliable pair joins to the other "
                         "scans: left out", names[i], ", ".join(group))
            continue
        best = max((p for p in pairs if i in (p.source, p.target)), key=lambda p: p.overlap, default=None)
        detail = (f"best overlap {best.overlap:.2f} with {names[best.target if best.source == i else best.source]}"
                  if best is not None else "no pair tried")
        _log.warning("global registration: %s overlaps no other scan reliably (%s): left out", names[i], detail)
    t3 = time.perf_counter()
    _log.info("global registration: %d scans, voxel %.2f mm, %d pairs tried, %d accepted, %d left out, %.1f s",
              n, voxel * 1e3, len(pairs), len(accepted), len(left_out), t3 - t0)
    return GlobalRegistration(poses, root, pairs, left_out, voxel,
                              {"features": t1 - t0, "pairs": t2 - t1, "tree": t3 - t2, "total": t3 - t0})
