"""Merging range scans from any source: poses (found or refined), then one fused mesh.

:func:`merge_scans` is the stage behind ``scanner merge``:

1. **Poses.** Given initial poses are used as they are; without them,
   :func:`scanner.registration.global_registration.register_globally` finds
   them (features, robust matching, a spanning set of reliable pairs), and
   names and leaves out the scans that overlap nothing.
2. **Refinement** (unless ``refine=False``): multiway ICP on every pair that
   overlaps, symmetric point-to-plane with a Tukey kernel, coarse to fine,
   and pose-graph optimisation with a line process
   (:func:`scanner.registration.multiview.register_views`, ``graph="overlap"``),
   so a loop's closure error is spread over the loop.
3. **Fusion** (:func:`scanner.merge.register_and_fuse.fuse`): confidence-weighted
   TSDF or screened Poisson, clean-up, small handles removed; no closure on a
   platform (the scans need not come from a turntable).

Distances scale with the scans: the global voxel is 1% of the largest scan,
the refinement works at half of it and the ICP gates at 3, 1.5 and 0.6 of it.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from calibration import frames
from calibration.errors import ScannerError
from scanner.fusion import meshing
from scanner.merge.register_and_fuse import ReconstructOptions, fuse
from scanner.merge.scan_inputs import ScanInput
from scanner.registration.global_registration import (
    GlobalOptions,
    GlobalRegistration,
    PairAlignment,
    auto_voxel_m,
    register_globally,
)
from scanner.registration.multiview import RegistrationOptions, RegistrationResult, register_views

log = logging.getLogger(__name__)

#: Fused pieces smaller than this fraction of the largest are dropped by a merge (the turntable
#: pipeline drops those under 5%). Scans from anywhere often cover an object only in part (a side never
#: scanned, a base never turned over), and the fused surface then falls into several real pieces: ten of
#: Stanford's dragon scans fused with Stanford's own poses give a second piece of 23 cm^2, 4.5% of the
#: largest and all of it within 1.25 mm of Stanford's reconstruction; dropping it cost 4 points of recall
#: over the observed surface (0.957 -> 0.912, ``benchmarks/merge_real.py``). Noise floaters are pieces of a
#: few voxels, far below 1%.
MERGE_MIN_COMPONENT_FRACTION = 0.01


@dataclass(frozen=True, kw_only=True)
class MergeOptions:
    """Settings of :func:`merge_scans`.

    Attributes
    ----------
    voxel_m : float or None
        Fusion voxel; None: the finest sample spacing of the scans (clipped to 0.2-4 mm).
    method : {"tsdf", "poisson"}
    refine : bool
        Refine the poses by multiway ICP and a pose graph.
    global_options : GlobalOptions
    registration_voxel_factor : float
        Refinement voxel as a fraction of the global voxel.
    fusion : ReconstructOptions or None
        Fusion settings (voxel and method are replaced by the fields above); None: defaults without
        platform closure, and only pieces under 1% of the largest dropped (:data:`MERGE_MIN_COMPONENT_FRACTION`).
    """

    voxel_m: float | None = None
    method: str = "tsdf"
    refine: bool = True
    global_options: GlobalOptions = field(default_factory=GlobalOptions)
    registration_voxel_factor: float = 0.5
    fusion: ReconstructOptions | None = None

    def __post_init__(self) -> None:
        if self.method not in ("tsdf", "poisson"):
            raise ValueError(f"method must be 'tsdf' or 'poisson', got {self.method!r}")
        if self.voxel_m is not None and not self.voxel_m > 0:
            raise ValueError(f"voxel_m must be positive, got {self.voxel_m}")


@dataclass(eq=False)
class MergeResult:
    """What :func:`merge_scans` produced.

    Attributes
    ----------
    names : list of str
    world_from_file : list of (4, 4) arrays or None
        Per input, the file's frame in the merged model's frame (None: left out).
    left_out : list of str
        Scans that overlap nothing reliably (not merged).
    global_registration : GlobalRegistration or None
    refinement : RegistrationResult or None
    mesh : meshing.CleanMesh
    voxel_m : float
    timings_s : dict
    kept : list of int
        The inputs merged (indices into ``names``), in the order the registration numbered them.
    """

    names: list[str]
    world_from_file: list[np.ndarray | None]
    left_out: list[str]
    global_registration: GlobalRegistration | None
    refinement: RegistrationResult | None
    mesh: meshing.CleanMesh
    voxel_m: float
    timings_s: dict[str, float]
    kept: list[int] = field(default_factory=list)

    def pair_report(self) -> list[dict]:
        """Every aligned pair: overlap, residual, accepted or not and why (global, then refinement)."""
        out = []
        if self.global_registration is not None:
            for p in self.global_registration.pairs:
                d = _pair_dict(p, self.names)
                d["stage"] = "global"
                out.append(d)
        if self.refinement is not None:
            for e in self.refinement.edges:
                kept = self.kept
                why = ("pruned by the pose graph: inconsistent with the other pairs" if e.pruned
                       else "accepted" if e.accepted else
                       "rejected: too little overlap or an implausible correction")
                out.append({"stage": "refinement", "source": self.names[kept[e.source_view]],
                            "target": self.names[kept[e.target_view]], "kind": e.kind,
                            "overlap": round(e.fitness, 4), "residual_mm": round(e.plane_rmse_m * 1e3, 4),
                            "correspondences": e.correspondences, "correction_deg": round(e.correction_deg, 4),
                            "correction_mm": round(e.correction_mm, 4),
                            "accepted": bool(e.accepted and not e.pruned), "reason": why})
        return out


def _pair_dict(p: PairAlignment, names: Sequence[str]) -> dict:
    d = p.to_dict()
    d["source"], d["target"] = names[p.source], names[p.target]
    return d


def _default_fusion_voxel(inputs: Sequence[ScanInput]) -> float:
    """The finest pixel footprint of the scans at their median depth (two pixels), clipped to 0.2-4 mm."""
    sizes = []
    for s in inputs:
        z = s.scan.depth[s.scan.valid]
        if len(z):
            sizes.append(float(np.median(z)) / float(s.scan.camera.K[0, 0]))
    if not sizes:
        raise ScannerError("the scans have no points")
    return float(np.clip(min(sizes), 0.0002, 0.004))


def merge_scans(inputs: Sequence[ScanInput], *, initial_poses: Sequence[np.ndarray] | None = None,
                options: MergeOptions | None = None, progress: bool = False) -> MergeResult:
    """Register (globally if no poses are given, then refined) and fuse range scans into one mesh.

    Parameters
    ----------
    inputs : sequence of ScanInput
    initial_poses : sequence of (4, 4) arrays, optional
        ``world_from_file`` per input.
    options : MergeOptions, optional
    progress : bool

    Raises
    ------
    ScannerError
        Fewer than one scan joins the others, or fusion produced nothing.
    """
    opt = options or MergeOptions()
    names = [s.name for s in inputs]
    if not inputs:
        raise ScannerError("no scans to merge")
    if initial_poses is not None and len(initial_poses) != len(inputs):
        raise ScannerError(f"{len(initial_poses)} initial poses for {len(inputs)} scans")
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    scans = [s.scan.with_pose(s.file_from_camera if initial_poses is None
                              else np.asarray(initial_poses[i], float) @ s.file_from_camera)
             for i, s in enumerate(inputs)]
    glob = None
    global_voxel = opt.global_options.voxel_m or auto_voxel_m(scans)
    if initial_poses is None and len(scans) > 1:
        glob = register_globally(scans, options=replace(opt.global_options, voxel_m=global_voxel), names=names)
        kept = [i for i in range(len(scans)) if glob.poses[i] is not None]
        scans = [scans[i].with_pose(glob.poses[i]) for i in kept]
    else:
        kept = list(range(len(scans)))
    left_out = [names[i] for i in range(len(inputs)) if i not in kept]
    if left_out:
        log.warning("merge: %s overlap%s no other scan reliably and %s left out",
                    ", ".join(left_out), "s" if len(left_out) == 1 else "", "is" if len(left_out) == 1 else "are")
    if len(kept) < 2 and len(inputs) > 1:
        raise ScannerError(f"no two scans overlap reliably ({', '.join(names)}); give initial poses (--poses) or "
                           f"scans that overlap")
    timings["global"] = time.perf_counter() - t0

    t = time.perf_counter()
    refinement = None
    if opt.refine and len(scans) > 1:
        v = opt.registration_voxel_factor * global_voxel
        reg = RegistrationOptions(voxel_m=v, max_distances_m=(3 * global_voxel, 1.5 * global_voxel, 0.6 * global_voxel),
                                  graph="overlap", turntable_sigma_deg=None, loop_closure=False, skip_edges=False,
                                  max_correction_m=5 * global_voxel, max_correction_deg=5.0,
                                  min_correspondences=50)
        refinement = register_views(scans, options=reg)
        scans = refinement.apply(scans)
    timings["refinement"] = time.perf_counter() - t

    t = time.perf_counter()
    voxel = opt.voxel_m or _default_fusion_voxel([inputs[i] for i in kept])
    fusion = opt.fusion or ReconstructOptions(close_on_platform=False, registration=None,
                                              min_component_fraction=MERGE_MIN_COMPONENT_FRACTION)
    fusion = replace(fusion, voxel_m=voxel, method=opt.method)
    mesh = fuse(scans, fusion, progress=progress)
    timings["fusion"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - t0

    world_from_file: list[np.ndarray | None] = [None] * len(inputs)
    for k, i in enumerate(kept):
        world_from_file[i] = scans[k].turntable_from_camera @ frames.invert(inputs[i].file_from_camera)
    log.info("merge: %d of %d scans merged, voxel %.2f mm, %d triangles, genus %s; %.1f s", len(kept), len(inputs),
             voxel * 1e3, len(mesh.triangles), mesh.stats.genus, timings["total"])
    return MergeResult(names, world_from_file, left_out, glob, refinement, mesh, voxel, timings, kept)
