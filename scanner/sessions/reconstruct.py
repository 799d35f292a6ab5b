"""Reconstructing a captured session offline, stage by stage through files.

Stages (each reads only what the previous ones left in the session folder):

1. ``scans``: the session's method turns the frames into range scans,
   ``scans/<label>.npz``, listed in ``scans/index.json`` (written last);
2. ``poses``: ICP and a pose graph refine the poses, ``poses.json``;
3. ``mesh``: TSDF fusion, meshing, cleaning, ``mesh.ply``.

``from_stage`` reruns from any stage, reusing the earlier stages' files; a
record of the run (options, timings, counts) goes to ``reconstruction.json``.
The stage functions are those of :mod:`scanner.merge.register_and_fuse`. Another
calibration (say, a later, better one) can be used instead of the session's;
``work_dir`` then keeps its stages apart from the session's own.

Stage 1 can also run a station at a time, in other processes or on other
machines (:func:`reconstruct_stations`), and be finished by
:func:`reconstruct_from_scans`: the same code as :func:`reconstruct_session`,
so the same scans and the same mesh (``scanner batch`` does this).
``reconstruction.json`` also records the stations used and the mesh's SHA-256,
so that a finished reconstruction can be recognised (the batch's resume rule).
"""

from __future__ import annotations

import functools
import hashlib
import json
import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from calibration.atomic_io import write_text_atomic
from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from scanner import __version__
from scanner.geometry.range_scan import RangeScan
from scanner.geometry.working_volume import WorkingVolume
from scanner.io import previews
from scanner.io.mesh import Mesh, write_mesh
from scanner.merge.register_and_fuse import Reconstruction, ReconstructOptions, fuse, register
from scanner.methods import method_class, method_names
from scanner.methods.base import MethodScan, ScanMethod, StationFrames
from scanner.progress.events import artifact, task
from scanner.registration.alignment_cache import AlignmentCache
from scanner.registration.multiview import RegistrationOptions
from scanner.registration.turntable_prior import turntable_prior
from scanner.sessions.folder import Session
from scanner.sessions.start import session_method

log = logging.getLogger(__name__)

STAGES = ("scans", "poses", "mesh")


@dataclass(eq=False)
class StreamedScans:
    """The ``scans`` stage done while capturing (:mod:`scanner.sessions.streaming`): the range scans
    (already saved under ``scans/``) in station order, their per-view timings, the method, the
    pairwise alignments computed so far, and when the last frame was written (``perf_counter``)."""

    scans: list[MethodScan]
    per_view: dict[str, list[float]]
    method: ScanMethod
    cache: AlignmentCache | None = None
    last_frame_time: float | None = None
    last_frame_cpu_s: float | None = None       # ``process_time`` then (CPU seconds of this process)


def default_voxel_m(camera_width: int) -> float:
    """About two camera pixels' footprint on the object at 1280 pixels; coarser for smaller cameras."""
    return float(np.clip(0.001 * 1280 / camera_width, 0.0007, 0.004))


def _turntable_step_deg(session: Session) -> float | None:
    """The turntable's step from its driver settings (``steps_per_rev``), if the rig file gives one."""
    settings = (session.manifest.devices.get("turntable") or {}).get("settings") or {}
    try:
        steps = float(settings["steps_per_rev"])
    except (KeyError, TypeError, ValueError):
        return None
    return 360.0 / steps if steps > 0 else None


def registration_options(session: Session, calibration: RigCalibration | None = None) -> RegistrationOptions:
    """Pose-refinement options from what the rig's calibration measured and its rig file states.

    The turntable prior's uncertainty comes from the calibration's turntable
    quality (angle scatter, axis residuals), the firmware's step and the rig
    file's stated repeatability (:mod:`scanner.registration.turntable_prior`);
    never from a simulator's own figures.
    """
    cal = calibration if calibration is not None else session.calibration
    prior = turntable_prior(cal.quality, step_deg=_turntable_step_deg(session),
                            repeatability_deg=session.manifest.turntable_repeatability_deg)
    log.info("turntable prior: %.3f deg about the axis, %.3f deg tilt, %.3f mm (%s)", prior.turntable_sigma_deg,
             prior.turntable_tilt_sigma_deg, prior.turntable_sigma_m * 1e3, prior.source)
    overrides = dict(method_class(session.manifest.method).registration_overrides) \
        if session.manifest.method in method_names() else {}
    if overrides:
        log.info("registration options of the %s method: %s", session.manifest.method, overrides)
    return prior.options(**overrides)


def default_options(session: Session, *, voxel_m: float | None = None, register_views: bool = True
                    ) -> ReconstructOptions:
    """The reconstruction options the demo uses, from the session's camera and its rig's calibration.

    The voxel: ``voxel_m``, else the one an imported session's manifest suggests
    (``devices["import"]["voxel_mm"]``, from its calibration), else from the camera's width.
    """
    m = session.manifest
    suggested = (m.devices.get("import") or {}).get("voxel_mm")
    voxel_m = voxel_m or (float(suggested) / 1000.0 if suggested else default_voxel_m(m.camera_size[0]))
    options = ReconstructOptions(voxel_m=voxel_m)
    if not register_views:
        return replace(options, registration=None)
    return replace(options, registration=registration_options(session))


def decoded_preview(ms: MethodScan) -> np.ndarray:
    """An RGB picture of a view's decoding: the projector column each pixel saw (structured light),
    else the range scan's depth; black where nothing was decoded."""
    proj_x = getattr(ms.products, "projector_x", None)
    if proj_x is not None and np.shape(proj_x) == ms.scan.valid.shape:
        return previews.colour_map(proj_x, np.isfinite(proj_x))
    return previews.colour_map(ms.scan.depth, ms.scan.valid)


def preview_points(scan: RangeScan, *, max_points: int = 20_000) -> np.ndarray:
    """Up to ``max_points`` of a range scan's points in the turntable frame, (N, 3) float32 (evenly thinned)."""
    points = scan.world_points()[0]
    step = max(1, -(-len(points) // max_points))
    return np.ascontiguousarray(points[::step], dtype=np.float32)


class StationsReader:
    """A session read through some of its stations only (a :class:`~scanner.methods.base.SessionReader`).

    ``indices`` None: every captured station. Records which stations the method listed
    (``listed``), so what a set of range scans was made from is known.
    """

    def __init__(self, session: Session, indices: Sequence[int] | None = None) -> None:
        self.session = session
        self.indices = None if indices is None else [int(i) for i in indices]
        self.listed: list[int] = []

    @property
    def projector_size(self) -> tuple[int, int] | None:
        return self.session.projector_size

    def captured_stations(self) -> list[StationFrames]:
        if self.indices is None:
            stations = self.session.captured_stations()
        else:
            stations = []
            for index in self.indices:
                rec = self.session.completed_record(index, verify=False)
                if rec is None:
                    raise ScannerError(f"station {index} of {self.session.path} is not captured; resume the scan "
                                       f"with 'scanner scan --resume {self.session.path}'")
                stations.append(StationFrames(rec.index, rec.angle_deg, tuple(f.name for f in rec.frames)))
        self.listed = [s.index for s in stations]
        return stations

    def load_frames(self, index: int, names: Sequence[str]) -> np.ndarray:
        return self.session.load_frames(index, names)


@dataclass(frozen=True)
class StationScans:
    """The range scans stage 1 saved for some stations (small: it travels between processes).

    Attributes
    ----------
    labels : list of str
        The scans' names; each is ``scans/<label>.npz`` of the work folder.
    points : list of int
        Points per scan.
    stations : list of int
        The stations the scans were made from.
    stage_s_per_view : dict
        Per-view timings of the method's steps, seconds.
    """

    labels: list[str]
    points: list[int]
    stations: list[int]
    stage_s_per_view: dict[str, list[float]]


def _invalidate_derived(work: Path) -> None:
    # Rebuilding the scans invalidates what was derived from the old ones: an interrupted rebuild must
    # not leave an index (or poses) that a later --from-stage run would take as matching.
    for stale in (work / "scans" / "index.json", work / "poses.json"):
        stale.unlink(missing_ok=True)


def _save_scans(session: Session, calibration: RigCalibration, work: Path, method_options: Mapping[str, str] | None,
                stations: Sequence[int] | None, progress: bool, per_view: dict[str, list[float]]):
    """Stage 1 for ``stations`` (None: all captured): the method's range scans, each saved as it comes."""
    m = session.manifest
    method = session_method(session, dict(method_options or {}))
    if stations is not None and not method.independent_stations:
        raise ScannerError(f"method {method.name!r} makes range scans from several stations together; "
                           f"build its scans for the whole session")
    volume = WorkingVolume(radius_m=m.working_radius_m, height_m=m.working_height_m)
    reader = StationsReader(session, stations)
    scans, labels, first = [], [], None
    folder = work / "scans"
    stream = method.range_scans(reader, calibration, volume=volume)
    total = method.scan_count(len(reader.captured_stations()))
    with task("range_scans", f"range scans ({method.name})", total=total, unit="scan", enabled=progress) as bar:
        for ms in stream:
            t = time.perf_counter()
            ms.scan.save(folder / f"{ms.label}.npz")
            per_view.setdefault("save_scan", []).append(time.perf_counter() - t)
            for k, v in ms.timings_s.items():
                per_view.setdefault(k, []).append(v)
            if ms.scan.count == 0:
                log.warning("%s produced no points inside the working volume", ms.label)
            first = first if first is not None else ms.products
            scans.append(ms.scan)
            labels.append(ms.label)
            bar.advance(scan=ms.label, points=ms.scan.count)
            artifact("decoded_map", functools.partial(decoded_preview, ms), enabled=progress, label=ms.label)
            artifact("points", functools.partial(preview_points, ms.scan), enabled=progress, label=ms.label)
    return scans, labels, first, method, reader.listed


def _write_index(work: Path, method_name: str, method_options: dict, labels: list[str], points: list[int],
                 stations: list[int]) -> None:
    if sum(points) == 0:
        raise ScannerError("no station produced any 3D points inside the working volume: is the object lit "
                           "and inside the working volume, and the calibration right?")
    write_text_atomic(work / "scans" / "index.json", json.dumps(
        {"method": method_name, "options": method_options, "scans": labels, "stations": stations}, indent=1))


def _build_scans(session: Session, calibration: RigCalibration, work: Path,
                 method_options: Mapping[str, str] | None, progress: bool, per_view: dict[str, list[float]]):
    _invalidate_derived(work)
    scans, labels, first, method, stations = _save_scans(session, calibration, work, method_options, None,
                                                         progress, per_view)
    _write_index(work, method.name, method.options_dict(), labels, [s.count for s in scans], stations)
    return scans, first, method


def reconstruct_stations(session: Session | str | Path, stations: Sequence[int] | None = None, *,
                         method_options: Mapping[str, str] | None = None,
                         calibration: RigCalibration | None = None, work_dir: Path | None = None) -> StationScans:
    """Stage 1 alone, for some stations: saves their range scans (``scans/<label>.npz``), not the index.

    Scans of all stations, made here station by station (or in separate
    processes) and finished by :func:`reconstruct_from_scans`, are the scans
    :func:`reconstruct_session` makes. ``stations`` None: every captured
    station (any method); else only methods whose scans each come from one
    station (``independent_stations``).
    """
    if not isinstance(session, Session):
        session = Session(session)
    work = Path(work_dir) if work_dir is not None else session.path
    _invalidate_derived(work)
    per_view: dict[str, list[float]] = {}
    scans, labels, _, _, listed = _save_scans(session, calibration if calibration is not None
                                              else session.calibration, work, method_options, stations,
                                              False, per_view)
    return StationScans(labels, [s.count for s in scans], listed, per_view)


def reconstruct_from_scans(session: Session | str | Path, parts: Sequence[StationScans], *,
                           options: ReconstructOptions | None = None,
                           method_options: Mapping[str, str] | None = None, progress: bool = True,
                           calibration: RigCalibration | None = None, work_dir: Path | None = None
                           ) -> Reconstruction:
    """Stages 2 and 3 on the scans :func:`reconstruct_stations` saved (in ``parts``' order).

    Writes ``scans/index.json`` as stage 1 of :func:`reconstruct_session`
    would, then registers, fuses and records exactly as it does.
    """
    if not isinstance(session, Session):
        session = Session(session)
    work = Path(work_dir) if work_dir is not None else session.path
    calibration = calibration if calibration is not None else session.calibration
    options = options or default_options(session)
    method = session_method(session, dict(method_options or {}))
    labels = [label for p in parts for label in p.labels]
    stations = [i for p in parts for i in p.stations]
    per_view: dict[str, list[float]] = {}
    for p in parts:
        for k, v in p.stage_s_per_view.items():
            per_view.setdefault(k, []).extend(v)
    t = time.perf_counter()
    _write_index(work, method.name, method.options_dict(), labels, [n for p in parts for n in p.points], stations)
    scans = _load_scans(work)
    timings = {"scans_load": time.perf_counter() - t}
    return _finish(session, work, scans, calibration, options=options, method_options=method_options,
                   method_name=method.name, from_stage="scans", mesh_path=None, progress=progress,
                   timings=timings, per_view=per_view, first=None)


def _load_scans(work: Path) -> list[RangeScan]:
    index = work / "scans" / "index.json"
    if not index.exists():
        raise ScannerError(f"{work} has no range scans yet; reconstruct from the first stage "
                           f"(--from-stage scans)")
    labels = json.loads(index.read_text())["scans"]
    return [RangeScan.load(work / "scans" / f"{label}.npz") for label in labels]


def _load_poses(work: Path, scans: list[RangeScan]) -> list[RangeScan]:
    path = work / "poses.json"
    if not path.exists():
        raise ScannerError(f"{work} has no poses.json; rerun from the poses stage (--from-stage poses)")
    poses = json.loads(path.read_text())["poses"]
    if len(poses) != len(scans):
        raise ScannerError(f"poses.json has {len(poses)} poses for {len(scans)} scans; rerun from the poses stage")
    return [s.with_pose(np.array(p, dtype=float)) for s, p in zip(scans, poses)]


def reconstruct_session(session: Session | str | Path, *, options: ReconstructOptions | None = None,
                        method_options: Mapping[str, str] | None = None, from_stage: str = "scans",
                        mesh_path: Path | None = None, progress: bool = True,
                        calibration: RigCalibration | None = None, work_dir: Path | None = None,
                        streamed: StreamedScans | None = None) -> Reconstruction:
    """Run the stages from ``from_stage`` on; writes ``mesh.ply`` (or ``mesh_path``).

    ``calibration`` replaces the session's; ``work_dir`` (default: the session
    folder) receives ``scans/``, ``poses.json``, ``mesh.ply`` and ``reconstruction.json``.
    ``streamed``: the scans stage was done during capture (:mod:`scanner.sessions.streaming`).
    """
    if not isinstance(session, Session):
        session = Session(session)
    work = Path(work_dir) if work_dir is not None else session.path
    work.mkdir(parents=True, exist_ok=True)
    calibration = calibration if calibration is not None else session.calibration
    if from_stage not in STAGES:
        raise ScannerError(f"unknown stage {from_stage!r}; stages: {', '.join(STAGES)}")
    if from_stage == "scans" and session.frames_removed:
        raise ScannerError(f"the frames of {session.path} were removed after its range scans were made "
                           f"(--keep-frames); reconstruct from them with --from-stage poses")
    options = options or default_options(session)
    timings: dict[str, float] = {}
    per_view: dict[str, list[float]] = {}
    first, method_name = None, session.manifest.method
    t = time.perf_counter()
    cache = None
    if streamed is not None:
        if from_stage != "scans":
            raise ScannerError("streamed range scans replace the scans stage; reconstruct from it")
        scans = [ms.scan for ms in streamed.scans]
        first = streamed.scans[0].products if streamed.scans else None
        per_view.update({k: list(v) for k, v in streamed.per_view.items()})
        _write_index(work, streamed.method.name, streamed.method.options_dict(), [ms.label for ms in streamed.scans],
                     [sc.count for sc in scans], [st.index for st in session.captured_stations()])
        method_name, cache = streamed.method.name, streamed.cache
    elif from_stage == "scans":
        scans, first, method = _build_scans(session, calibration, work, method_options, progress, per_view)
        method_name = method.name
    else:
        if method_options:
            raise ScannerError("--method-option changes the range scans: rerun from the scans stage")
        source = work
        if (not (work / "scans" / "index.json").exists() and calibration is session.calibration
                and (session.path / "scans" / "index.json").exists()):
            source = session.path       # a new work folder reprocessing the session's own range scans
        scans = _load_scans(source)
    timings["scans"] = time.perf_counter() - t
    return _finish(session, work, scans, calibration, options=options, method_options=method_options,
                   method_name=method_name, from_stage=from_stage, mesh_path=mesh_path, progress=progress,
                   timings=timings, per_view=per_view, first=first, cache=cache, streamed=streamed)


def _finish(session: Session, work: Path, scans: list[RangeScan], calibration: RigCalibration, *,
            options: ReconstructOptions, method_options: Mapping[str, str] | None, method_name: str,
            from_stage: str, mesh_path: Path | None, progress: bool, timings: dict[str, float],
            per_view: dict[str, list[float]], first, cache: AlignmentCache | None = None,
            streamed: StreamedScans | None = None) -> Reconstruction:
    """Stages 2 (unless from the mesh stage) and 3, the mesh and ``reconstruction.json`` (written last)."""
    t = time.perf_counter()
    reg = None
    if from_stage == "mesh":
        scans = _load_poses(work, scans)
    else:
        with task("registration", "registering the views (ICP, pose graph)", total=len(scans), unit="view",
                  enabled=progress and options.registration is not None) as bar:
            reg = register(work, scans, options, cache=cache)
            bar.advance(len(scans))
        if reg is not None:
            scans = reg.apply(scans)
    timings["registration"] = time.perf_counter() - t
    t = time.perf_counter()
    mesh = fuse(scans, options, progress=progress, timings=per_view)
    timings["fusion_meshing"] = time.perf_counter() - t
    out = mesh_path or work / "mesh.ply"
    # The record describes the mesh beside it: gone while that mesh is being replaced.
    (work / "reconstruction.json").unlink(missing_ok=True)
    write_mesh(out, Mesh(mesh.vertices, mesh.triangles, mesh.normals,
                         ["scanner " + __version__, f"session {session.path.name}, method {method_name}"],
                         colours=mesh.colours))
    if streamed is not None and streamed.last_frame_time is not None:
        timings["mesh_after_last_frame"] = time.perf_counter() - streamed.last_frame_time
        if streamed.last_frame_cpu_s is not None:      # what a quiet machine would take, about
            timings["mesh_after_last_frame_cpu"] = time.process_time() - streamed.last_frame_cpu_s
    calibration_name = "session" if calibration is session.calibration else calibration.source
    artifact("mesh", lambda: Path(out), enabled=progress, triangles=len(mesh.triangles), calibration=calibration_name)
    index = work / "scans" / "index.json"
    stations = json.loads(index.read_text()).get("stations") if index.exists() else None
    mesh_bytes = out.read_bytes()
    record = {"software": f"scanner {__version__}", "from_stage": from_stage, "mesh": str(out),
              "mesh_sha256": hashlib.sha256(mesh_bytes).hexdigest(), "mesh_bytes": len(mesh_bytes),
              "options": asdict(options), "method_options": dict(method_options or {}), "timings_s": timings,
              "stations": stations, "points_per_scan": [s.count for s in scans],
              "mesh_stats": mesh.stats.to_dict()}
    record["calibration"] = calibration_name
    write_text_atomic(work / "reconstruction.json", json.dumps(record, indent=1, default=str))
    return Reconstruction(scans, reg, mesh.vertices, mesh.triangles, mesh.normals, mesh.stats, first,
                          timings, per_view, mesh.colours)
