"""The method-independent reconstruction stages: pose refinement and fusion into a mesh.

Range scans come from a scan method (:mod:`scanner.methods`); then

2. :func:`register` refines their poses by ICP and a pose graph, ``poses.json``;
3. :func:`fuse` fuses them (TSDF), meshes, closes the bottom on the platform
   and cleans the mesh.

:mod:`scanner.sessions.reconstruct` runs them on a session, stage by stage
through files, so any stage can be rerun alone without the hardware.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from calibration.atomic_io import write_text_atomic
from calibration.errors import ScannerError
from scanner.fusion import meshing
from scanner.fusion.platform_closure import close_on_platform
from scanner.fusion.poisson import poisson_mesh
from scanner.fusion.topology import remove_small_handles
from scanner.fusion.tsdf import TsdfVolume
from scanner.fusion.weights import WeightOptions, fusion_weights
from scanner.geometry.range_scan import RangeScan
from scanner.io.srgb import linear_to_srgb8
from scanner.progress.events import task
from scanner.registration.alignment_cache import AlignmentCache
from scanner.registration.multiview import RegistrationOptions, RegistrationResult, register_views

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ReconstructOptions:
    """Settings of the reconstruction stages.

    Attributes
    ----------
    voxel_m : float
        TSDF voxel size.
    registration : RegistrationOptions or None
        None skips the refinement (poses from the turntable angles only).
    min_component_fraction : float
        Mesh pieces smaller than this fraction of the largest are removed.
    weight_threshold : float
        Voxels with less fused confidence than this are not meshed. Low: a
        surface seen only at grazing angles by a few views is still the best
        estimate there is; outliers are removed as small pieces.
    close_on_platform : bool
        Close the open bottom with a skirt and a cap on the platform plane
        (:mod:`scanner.fusion.platform_closure`).
    max_rim_height_m : float
        Only a bottom rim entirely below this height (or six voxels, if more)
        is closed on the platform.
    max_hole_radius_m : float or None
        Other holes up to this radius are filled (None: leave them open).
    method : {"tsdf", "poisson"}
        Confidence-weighted TSDF fusion (Curless & Levoy) or screened Poisson.
    weights : WeightOptions
        The per-pixel fusion weights (:mod:`scanner.fusion.weights`).
    max_handle_loop_voxels : float or None
        Handles of the mesh whose shortest loop is at most this many voxels long are
        spurious (fusion noise across a thin gap) and are cut and capped
        (:mod:`scanner.fusion.topology`); None keeps every handle.

    Larger openings are left open on purpose: a surface invented over a large
    unseen region (the underside of an overhang) would be watertight but
    wrong, and the mesh statistics say the mesh is not closed.
    """

    voxel_m: float = 0.001
    registration: RegistrationOptions | None = field(default_factory=RegistrationOptions)
    min_component_fraction: float = 0.05
    weight_threshold: float = 0.01
    close_on_platform: bool = True
    max_rim_height_m: float = 0.015
    max_hole_radius_m: float | None = 0.03
    method: str = "tsdf"
    weights: WeightOptions = field(default_factory=WeightOptions)
    max_handle_loop_voxels: float | None = 12.0


@dataclass(eq=False)
class Reconstruction:
    """What the stages produced (also on disk)."""

    scans: list[RangeScan]
    registration: RegistrationResult | None
    vertices: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray
    mesh_stats: meshing.MeshStats
    first_view: object | None       # the method's products for the first scan (previews)
    timings_s: dict[str, float]
    stage_s_per_view: dict[str, list[float]]
    colours: np.ndarray | None = None   # (V, 3) uint8 sRGB, when the scans had colour


def register(session: Path, scans: list[RangeScan], options: ReconstructOptions, *,
             cache: AlignmentCache | None = None) -> RegistrationResult | None:
    """Stage 2: refine the view poses; writes ``poses.json``. ``cache``: alignments computed before."""
    if options.registration is None:
        poses = [s.turntable_from_camera for s in scans]
        result = None
    else:
        result = register_views(scans, options=options.registration, cache=cache)
        poses = result.poses
    write_text_atomic(session / "poses.json", json.dumps(
        {"frame": "turntable_from_camera per view", "poses": [np.asarray(p).tolist() for p in poses]}, indent=1))
    return result


def fuse(scans: list[RangeScan], options: ReconstructOptions, *, progress: bool = True,
         timings: dict[str, list[float]] | None = None):
    """Stage 3: fusion (confidence-weighted TSDF, or screened Poisson) and meshing; vertex colours when the
    scans have colour (TSDF only)."""
    if options.method == "poisson":
        with task("fusion", "fusing the views (screened Poisson)", total=1, unit="step", enabled=progress) as bar:
            weights = [fusion_weights(s, options=options.weights) for s in scans]
            v, f = poisson_mesh(scans, voxel_m=options.voxel_m, weights=weights)
            bar.advance()
    else:
        volume = TsdfVolume(voxel_m=options.voxel_m, colour=any(s.colour is not None for s in scans))
        with task("fusion", "fusing the views (TSDF)", total=len(scans), unit="view", enabled=progress) as bar:
            for scan in scans:
                t0 = time.perf_counter()
                volume.integrate(scan, fusion_weights(scan, options=options.weights))
                if timings is not None:
                    timings.setdefault("integrate", []).append(time.perf_counter() - t0)
                bar.advance()
    with task("meshing", "meshing", total=5, unit="step", enabled=progress) as bar:
        if options.method != "poisson":
            bar.update(step="marching cubes")
            v, f = volume.extract_mesh(weight_threshold=options.weight_threshold)
        if len(f) == 0:
            raise ScannerError("fusion produced an empty surface: the views do not agree or saw too little; "
                               "check the calibration and that the object is lit")
        bar.advance(step="small pieces")
        v, f, _ = meshing.remove_small_components(v, f, min_area_fraction=options.min_component_fraction)
        bar.advance(step="closing on the platform")
        if options.close_on_platform:
            # Coarse volumes end their surface further above the platform: allow a few voxels.
            rim_m = max(options.max_rim_height_m, 6 * options.voxel_m)
            v, f, closed = close_on_platform(v, f, platform_z_m=0.0, max_rim_height_m=rim_m)
            log.info("bottom rim %s on the platform", "closed" if closed else "not closed")
        bar.advance(step="clean-up")
        mesh = meshing.clean_mesh(v, f, min_area_fraction=options.min_component_fraction,
                                  max_hole_radius_m=options.max_hole_radius_m)
        bar.advance(step="topology")
        if options.max_handle_loop_voxels is not None and mesh.stats.genus:
            before = mesh.stats.genus
            v, f, removed = remove_small_handles(mesh.vertices, mesh.triangles,
                                                 max_loop_m=options.max_handle_loop_voxels * options.voxel_m)
            if removed:
                mesh = meshing.clean_mesh(v, f, min_area_fraction=options.min_component_fraction,
                                          max_hole_radius_m=options.max_hole_radius_m)
                log.info("topology: %d spurious handle(s) removed, genus %d -> %s", removed, before,
                         mesh.stats.genus)
        if options.method != "poisson" and volume.colour:
            mesh.colours = vertex_colours(volume, mesh.vertices)
        bar.advance(step="done")
    return mesh


def vertex_colours(volume: TsdfVolume, vertices: np.ndarray) -> np.ndarray | None:
    """sRGB colours of ``vertices`` from the volume's colour channel, (V, 3) uint8, or None if it has none.

    Vertices the fusion gave no colour (the cap closed on the platform, filled holes, surfaces seen
    only at grazing light) take the colour of the nearest coloured vertex.
    """
    linear = volume.colour_at(vertices)
    known = np.isfinite(linear).all(axis=1)
    if not known.any():
        return None
    if not known.all():
        _, nearest = cKDTree(vertices[known]).query(vertices[~known])
        linear[~known] = linear[known][nearest]
    return linear_to_srgb8(linear)
