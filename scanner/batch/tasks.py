"""The tasks of a batch graph: what runs on a worker, one function per kind of task.

Each takes a :class:`~scanner.batch.plan.SessionJob` (paths and options,
a few hundred bytes) and returns a small record: frames and range scans
travel as files, never as arrays in the graph.

- :func:`scan_stations`: stage 1 for one station (or a whole session for
  methods that combine stations): its frames read, decoded, triangulated and
  saved as ``scans/<label>.npz``
  (:func:`scanner.sessions.reconstruct.reconstruct_stations`);
- :func:`register_and_fuse`: stages 2 and 3 of one session from those files,
  its mesh and ``reconstruction.json``
  (:func:`scanner.sessions.reconstruct.reconstruct_from_scans`);
- :func:`evaluate`: the mesh against the session's ground truth, where a
  simulated session has one (``evaluation.json``).

The functions know nothing of Dask: called in order in one process they
reconstruct a session too (the tests do so).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import socket
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from scanner.batch.plan import EVALUATION, GROUND_TRUTH, RECORD, SESSION_FILES, SessionJob
from scanner.batch.storage import Staging, staged, work_folder
from scanner.sessions.folder import Session
from scanner.sessions.reconstruct import StationScans, reconstruct_from_scans, reconstruct_stations
from scanner.threads import use_one_thread


@dataclass
class TaskTiming:
    """How long a task took, where."""

    wall_s: float = 0.0
    cpu_s: float = 0.0              # CPU time of the worker process during the task
    started: float = 0.0            # Unix time
    worker: str = ""                # host:pid:thread, the worker thread that ran it


@dataclass(frozen=True)
class ScansDone:
    scans: StationScans
    timing: TaskTiming


@dataclass(frozen=True)
class SessionDone:
    """A reconstructed session (its files are in the job's work location)."""

    views: int
    points: int
    vertices: int
    triangles: int
    watertight: bool
    mesh_sha256: str
    timings_s: dict[str, float]
    stage_s_per_view: dict[str, list[float]]
    timing: TaskTiming
    scan_timings: list[TaskTiming] = field(default_factory=list)


@dataclass(frozen=True)
class EvaluationDone:
    accuracy: dict
    timing: TaskTiming


@contextlib.contextmanager
def _timed() -> Iterator[TaskTiming]:
    use_one_thread()        # one task per worker thread: the kernels' own pools would oversubscribe the cores
    timing = TaskTiming(started=time.time(),
                        worker=f"{socket.gethostname()}:{os.getpid()}:{threading.current_thread().name}")
    wall, cpu = time.perf_counter(), time.process_time()
    yield timing
    timing.wall_s = time.perf_counter() - wall
    timing.cpu_s = time.process_time() - cpu


def _relative(session: Session, path: Path) -> str:
    return path.relative_to(session.path).as_posix()


def _open(stage: Staging) -> Session:
    stage.fetch(SESSION_FILES)
    return Session(stage.path)


def scan_stations(job: SessionJob, stations: Sequence[int] | None) -> ScansDone:
    """Range scans of ``stations`` (None: all, in one go) saved in the job's work location."""
    with _timed() as timing, staged(job.session) as stage, work_folder(job.work) as work:
        session = _open(stage)
        stage.fetch(folders=[_relative(session, session.station_dir(i)) for i in (stations or job.stations)])
        if not job.work.is_local:
            for stale in ("scans/index.json", "poses.json"):     # as reconstruct_stations does locally
                (job.work / stale).remove()
        scans = reconstruct_stations(session, stations, method_options=job.method_options, work_dir=work)
        if not job.work.is_local:
            for label in scans.labels:
                (job.work / f"scans/{label}.npz").put(work / "scans" / f"{label}.npz")
    return ScansDone(scans, timing)


def register_and_fuse(job: SessionJob, parts: Sequence[ScansDone]) -> SessionDone:
    """Stages 2 and 3 of the session from the saved scans; its results written where they belong,
    ``reconstruction.json`` last."""
    with _timed() as timing, staged(job.session) as stage, work_folder(job.work) as work:
        session = _open(stage)
        scans = [p.scans for p in parts]
        if not job.work.is_local:
            Staging(job.work, work).fetch([f"scans/{label}.npz" for s in scans for label in s.labels])
            (job.work / RECORD).remove()          # the record describes the mesh beside it
        result = reconstruct_from_scans(session, scans, options=job.options, method_options=job.method_options,
                                        progress=False, work_dir=work)
        mesh = (work / "mesh.ply").read_bytes()
        if not job.work.is_local:
            for name in ("scans/index.json", "poses.json", "mesh.ply"):
                (job.work / name).put(work / name)
            record = json.loads((work / RECORD).read_text())
            record["mesh"] = str(job.work / "mesh.ply")
            (job.work / RECORD).write_text(json.dumps(record, indent=1))
    return SessionDone(len(result.scans), int(sum(s.count for s in result.scans)), len(result.vertices),
                       len(result.triangles), bool(result.mesh_stats.watertight),
                       hashlib.sha256(mesh).hexdigest(), result.timings_s, result.stage_s_per_view, timing,
                       [p.timing for p in parts])


def evaluate(job: SessionJob, mesh: SessionDone | str) -> EvaluationDone:
    """The mesh (made by ``mesh``, or with this SHA-256) against the ground truth
    (:func:`scanner.demo.evaluation.evaluate_mesh`); writes ``evaluation.json``."""
    from scanner.demo.evaluation import evaluate_mesh
    from scanner.io.ply import read_ply

    with _timed() as timing, staged(job.session) as truth, staged(job.work) as work:
        truth.fetch([GROUND_TRUTH])
        work.fetch(["mesh.ply"])
        ours, gt = read_ply(work.path / "mesh.ply"), read_ply(truth.path / GROUND_TRUTH)
        accuracy = evaluate_mesh(ours.vertices, ours.triangles, gt.vertices, gt.triangles).to_dict()
        sha = mesh.mesh_sha256 if isinstance(mesh, SessionDone) else mesh
        (job.work / EVALUATION).write_text(json.dumps({"mesh_sha256": sha, "accuracy": accuracy}, indent=1))
    return EvaluationDone(accuracy, timing)
