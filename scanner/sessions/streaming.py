"""Reconstruction that keeps pace with capture: each station is processed while the next is captured.

A :class:`StreamingReconstruction` is attached to a capture
(:func:`scanner.sessions.start.start_scan` / ``resume_scan`` with ``stream=``):
every station whose ``station.json`` has been written (its frames are on disk
and checksummed) goes to one worker thread, which turns it into its range scan
(``scans/station_NNN.npz``, exactly what the ``scans`` stage of
:func:`scanner.sessions.reconstruct.reconstruct_session` writes) and aligns it
with the views before it for the registration (:class:`AlignmentCache`). The
numerical work releases the GIL (OpenCV, numpy, the compiled kernels, open3d's
ICP), so it runs beside the capture loop. When the capture ends,
:meth:`StreamingReconstruction.finish` completes the stages as
``reconstruct_session`` does (the index of the scans, registration, fusion,
meshing, ``reconstruction.json``), so a streamed session ends with the same
files as one reconstructed afterwards.

Nothing of the capture depends on the worker: the frames and station records
are written by the capture as before, the worker only writes under ``scans/``
(atomically), and ``scans/index.json`` (which marks the stage complete) only in
:meth:`finish`. A killed run leaves the same resumable session as without
streaming; stations captured by an earlier run are processed at the start of
the next one.

Methods whose range scans span several stations (the laser's sectors) are not
streamed (``ScanMethod.independent_stations``); they reconstruct after the capture.
"""

from __future__ import annotations

import functools
import logging
import threading
import time
from collections.abc import Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from scanner.geometry.working_volume import WorkingVolume
from scanner.merge.register_and_fuse import Reconstruction, ReconstructOptions
from scanner.methods.base import MethodScan, StationFrames
from scanner.progress.events import artifact, task
from scanner.registration.alignment_cache import AlignmentCache
from scanner.registration.multiview import icp_settings, ring_pairs
from scanner.sessions.folder import Session, StationRecord
from scanner.sessions.reconstruct import (
    StreamedScans,
    decoded_preview,
    default_options,
    preview_points,
    reconstruct_session,
)
from scanner.sessions.start import session_method

log = logging.getLogger(__name__)


class _OneStation:
    """A :class:`scanner.methods.base.SessionReader` that shows one captured station of a session."""

    def __init__(self, session: Session, station: StationFrames) -> None:
        self._session, self._station = session, station

    @property
    def projector_size(self):
        return self._session.projector_size

    def captured_stations(self) -> list[StationFrames]:
        return [self._station]

    def load_frames(self, index: int, names):
        return self._session.load_frames(index, names)


class StreamingReconstruction:
    """Range scans (and their pairwise alignments) made in a worker thread as stations are captured.

    Parameters
    ----------
    session : Session
    options : ReconstructOptions, optional
        Default: :func:`scanner.sessions.reconstruct.default_options` of the session.
    method_options, calibration, work_dir, progress
        As for :func:`scanner.sessions.reconstruct.reconstruct_session`.
    """

    def __init__(self, session: Session, *, options: ReconstructOptions | None = None,
                 method_options: Mapping[str, str] | None = None, calibration: RigCalibration | None = None,
                 work_dir: Path | None = None, progress: bool = False) -> None:
        self.session = session
        self.options = options or default_options(session)
        self.method_options = dict(method_options or {})
        self.calibration = calibration if calibration is not None else session.calibration
        self.work = Path(work_dir) if work_dir is not None else session.path
        self.progress = progress
        self.method = session_method(session, self.method_options)
        m = session.manifest
        self.volume = WorkingVolume(radius_m=m.working_radius_m, height_m=m.working_height_m)
        self.views = len(m.stations)
        self.cache = AlignmentCache()
        self.scans: dict[int, list[MethodScan]] = {}
        self.per_view: dict[str, list[float]] = {}
        self.last_frame_time: float | None = None
        self.last_frame_cpu_s: float | None = None
        self._lock = threading.Lock()
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="scanner-stream")
        self._jobs: list[Future] = []
        # Rebuilding the scans invalidates what was derived from old ones (as in the scans stage).
        (self.work / "scans").mkdir(parents=True, exist_ok=True)
        for stale in (self.work / "scans" / "index.json", self.work / "poses.json"):
            stale.unlink(missing_ok=True)

    @property
    def enabled(self) -> bool:
        """Whether the session's method makes one range scan per station (else nothing is streamed)."""
        return bool(self.method.independent_stations)

    def submit(self, record: StationRecord) -> None:
        """Process station ``record.index`` (its record is written and its frames verified) in the worker."""
        self.last_frame_time, self.last_frame_cpu_s = time.perf_counter(), time.process_time()
        if not self.enabled:
            return
        station = StationFrames(record.index, record.angle_deg, tuple(f.name for f in record.frames))
        self._jobs.append(self._pool.submit(self._process, station))

    def submit_completed(self) -> None:
        """Queue the stations that are already complete (captured by an earlier run)."""
        for index in self.session.completed_indices():
            record = self.session.read_record(index)
            if record is not None:
                self.submit(record)
        self.last_frame_time = None

    def _process(self, station: StationFrames) -> None:
        made = []           # a station captured again (a damaged one) replaces what it gave before
        reader = _OneStation(self.session, station)
        with task("range_scans", f"range scans ({self.method.name}), station {station.index} beside the capture",
                  total=self.method.scan_count(1), unit="scan", enabled=self.progress) as bar:
            for ms in self.method.range_scans(reader, self.calibration, volume=self.volume):
                t = time.perf_counter()
                ms.scan.save(self.work / "scans" / f"{ms.label}.npz")
                with self._lock:
                    self.per_view.setdefault("save_scan", []).append(time.perf_counter() - t)
                    for k, v in ms.timings_s.items():
                        self.per_view.setdefault(k, []).append(v)
                made.append(ms)
                bar.advance(scan=ms.label, points=ms.scan.count)
                artifact("decoded_map", functools.partial(decoded_preview, ms), enabled=self.progress,
                         label=ms.label)
                artifact("points", functools.partial(preview_points, ms.scan), enabled=self.progress,
                         label=ms.label)
                if ms.scan.count == 0:
                    log.warning("%s produced no points inside the working volume", ms.label)
        with self._lock:
            self.scans[station.index] = made
        reg = self.options.registration
        if reg is not None:
            with self._lock:
                done = {i: v[0].scan for i, v in self.scans.items() if len(v) == 1}
            t = time.perf_counter()
            self.cache.prefetch(done, ring_pairs(self.views, station.index, reg), voxel_m=reg.voxel_m,
                                **icp_settings(reg))
            with self._lock:
                self.per_view.setdefault("register_prefetch", []).append(time.perf_counter() - t)

    def wait(self) -> None:
        """Wait for the submitted stations (re-raising the worker's error)."""
        for job in self._jobs:
            job.result()

    def abandon(self) -> None:
        """Stop after the station in progress (the capture stopped); nothing more is written."""
        for job in self._jobs:
            job.cancel()
        self._pool.shutdown(wait=True, cancel_futures=True)

    def finish(self, *, mesh_path: Path | None = None) -> Reconstruction:
        """Wait for the worker, then index the scans, register, fuse and write the mesh.

        The result and the files are those of ``reconstruct_session`` run after the capture.
        """
        try:
            self.wait()
        finally:
            self._pool.shutdown(wait=True)
        if not self.enabled:
            result = reconstruct_session(self.session, options=self.options, method_options=self.method_options,
                                         mesh_path=mesh_path, progress=self.progress,
                                         calibration=self.calibration, work_dir=self.work)
        else:
            captured = [s.index for s in self.session.captured_stations()]
            missing = [i for i in captured if i not in self.scans]
            if missing:
                raise ScannerError(f"stations {missing} were captured but not processed; reconstruct the "
                                   f"session with 'scanner reconstruct {self.session.path}'")
            scans = [ms for i in captured for ms in self.scans[i]]
            result = reconstruct_session(self.session, options=self.options, method_options=self.method_options,
                                         mesh_path=mesh_path, progress=self.progress,
                                         calibration=self.calibration, work_dir=self.work,
                                         streamed=StreamedScans(scans, dict(self.per_view), self.method, self.cache,
                                                                self.last_frame_time, self.last_frame_cpu_s))
        return result
