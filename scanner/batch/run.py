"""Running a batch: the sessions planned, their task graph submitted to Dask, the results collected.

Per session, a graph of the tasks of :mod:`scanner.batch.tasks`::

    scan (station 0) ─┐
    scan (station 1) ─┼─> fuse (registration, fusion, mesh) ─> evaluate (where there is ground truth)
    ...              ─┘

(methods that combine stations, the laser's sectors, have one scan task for
the whole session). Sessions are submitted in order, with priorities
(:func:`priorities`) that run a session's fusion after the next session's
scans have started: meshes come out one after another while every worker
stays busy, and the batch does not end with one fusion running alone while
the other workers wait (the scheduler must send ready tasks to the workers
at once for that, which a local cluster's does: :mod:`scanner.batch.cluster`).
A task that raises fails its
session, with the reason in the summary; the other sessions go on. A worker
lost mid-task (killed, out of memory, its machine gone) is the scheduler's
business: it runs the task again elsewhere, up to
``distributed.scheduler.allowed-failures`` times.
"""

from __future__ import annotations

import json
import logging
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from calibration.errors import ScannerError
from scanner.batch import tasks
from scanner.batch.cluster import ClusterInfo, check_workers, dask_client, describe
from scanner.batch.plan import Planned, ReconstructionSettings, find_sessions, plan_sessions
from scanner.batch.storage import Location
from scanner.batch.summary import DONE, FAILED, SKIPPED, BatchSummary, SessionRow
from scanner.batch.warm import warm_workers
from scanner.progress.events import task

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class BatchOptions:
    """Options of :func:`run_batch`.

    Attributes
    ----------
    sessions : tuple of str
        Session folders, demo folders or glob patterns (local paths or fsspec URLs).
    settings : ReconstructionSettings
        The ``scanner reconstruct`` flags (method options, voxel, registration).
    out_root : str or None
        Write each session's results to ``OUT_ROOT/<name>`` instead of into the session.
    scheduler : str or None
        Address of a running Dask scheduler; None starts a local cluster of ``workers`` processes.
    workers : int or None
        Local worker processes (default one per core).
    force : bool
        Reconstruct finished sessions again.
    evaluate : bool
        Median error against the ground truth where a session has one.
    progress : bool
        Report progress (one task over all the graph's tasks, :mod:`scanner.progress.events`).
    summary : str or None
        Where to write the summary JSON (a path or URL); None: nowhere.
    dashboard_address : str
        Where a local cluster serves its dashboard (another port is taken if this one is busy).
    """

    sessions: tuple[str, ...]
    settings: ReconstructionSettings = field(default_factory=ReconstructionSettings)
    out_root: str | None = None
    scheduler: str | None = None
    workers: int | None = None
    force: bool = False
    evaluate: bool = True
    progress: bool = True
    summary: str | None = None
    dashboard_address: str = "127.0.0.1:8787"


@dataclass
class _SessionFutures:
    scans: list = field(default_factory=list)
    groups: list = field(default_factory=list)
    fuse: object | None = None
    evaluate: object | None = None

    def all(self) -> list:
        return self.scans + [f for f in (self.fuse, self.evaluate) if f is not None]


def _needs_evaluation(p: Planned, evaluate: bool) -> bool:
    return evaluate and p.job is not None and p.job.has_truth and (not p.finished or p.evaluation is None)


def priorities(k: int, n: int) -> tuple[int, int]:
    """Dask priorities (higher first) of session ``k`` of ``n``: its scans', and its fusion's (and
    evaluation's), which come after the next session's scans and before the one after it."""
    return 2 * (n - k), 2 * (n - k) - 3


def submit(client, planned: Sequence[Planned], *, evaluate: bool = True) -> list[_SessionFutures | None]:
    """The graph of every session that has work, submitted; None for sessions with nothing to run."""
    token = uuid.uuid4().hex[:8]
    out: list[_SessionFutures | None] = []
    n = len(planned)
    for k, p in enumerate(planned):
        if p.job is None:
            out.append(None)
            continue
        job, futures = p.job, _SessionFutures()
        scan_priority, fuse_priority = priorities(k, n)
        if not p.finished:
            for j, group in enumerate(job.station_groups()):
                futures.groups.append(group)
                futures.scans.append(client.submit(tasks.scan_stations, job, group, key=f"scan-{token}-{k}-{j}",
                                                   priority=scan_priority, pure=False))
            futures.fuse = client.submit(tasks.register_and_fuse, job, futures.scans, key=f"fuse-{token}-{k}",
                                         priority=fuse_priority, pure=False)
        if _needs_evaluation(p, evaluate):
            mesh = futures.fuse if futures.fuse is not None else p.record["mesh_sha256"]
            futures.evaluate = client.submit(tasks.evaluate, job, mesh, key=f"evaluate-{token}-{k}",
                                             priority=fuse_priority, pure=False)
        out.append(futures if futures.all() else None)
    return out


def _reason(future, what: str) -> str:
    e = future.exception()
    if isinstance(e, ScannerError):
        return f"{what}: {e}"
    name = type(e).__name__
    if name == "KilledWorker":
        return f"{what}: every worker that ran it died ({e})"
    if name == "CancelledError" or future.status == "cancelled":
        return f"{what}: cancelled"
    return f"{what}: {name}: {e}"


def _row(p: Planned, futures: _SessionFutures | None) -> SessionRow:
    row = SessionRow(p.name, str(p.session), str(p.work), FAILED if p.error else SKIPPED)
    if p.error:
        row.reason = p.error
        return row
    row.method = p.job.method
    if p.finished:
        _from_record(row, p.record)
        if p.evaluation is not None:
            _accuracy(row, p.evaluation["accuracy"])
    if futures is None:
        return row
    timings: list[tuple[str, tasks.TaskTiming]] = []
    unfinished = [(g, f) for g, f in zip(futures.groups, futures.scans) if f.status != "finished"]
    if unfinished:
        # The task that failed, not one cancelled because of it.
        group, f = next(((g, f) for g, f in unfinished if f.status == "error"), unfinished[0])
        row.status, row.reason = FAILED, _reason(f, "scans" if group is None else f"scans of station {group[0]}")
        return row
    timings += [("scans", f.result().timing) for f in futures.scans]
    if futures.fuse is not None:
        if futures.fuse.status != "finished":
            row.status, row.reason = FAILED, _reason(futures.fuse, "registration and fusion")
            return row
        done: tasks.SessionDone = futures.fuse.result()
        row.status = DONE
        row.views, row.points, row.triangles, row.watertight = done.views, done.points, done.triangles, \
            done.watertight
        timings.append(("register_fuse", done.timing))
        row.stage_s = {**done.timings_s, **{k: float(sum(v)) for k, v in done.stage_s_per_view.items()}}
    if futures.evaluate is not None:
        if futures.evaluate.status == "finished":
            ev: tasks.EvaluationDone = futures.evaluate.result()
            _accuracy(row, ev.accuracy)
            timings.append(("evaluate", ev.timing))
        else:
            row.reason = _reason(futures.evaluate, "evaluation")
    for kind, t in timings:
        row.stage_cpu_s[kind] = row.stage_cpu_s.get(kind, 0.0) + t.cpu_s
        row.task_cpu_s.setdefault(kind, []).append(t.cpu_s)
        row.tasks.append({"kind": kind, "worker": t.worker, "started": t.started, "wall_s": t.wall_s,
                          "cpu_s": t.cpu_s})
    row.cpu_s = float(sum(t.cpu_s for _, t in timings))
    if timings:
        start = min(t.started for _, t in timings)
        row.wall_s = max(t.started + t.wall_s for _, t in timings) - start
    return row


def _from_record(row: SessionRow, record: dict) -> None:
    row.views = len(record.get("points_per_scan", []))
    row.points = int(sum(record.get("points_per_scan", [])))
    stats = record.get("mesh_stats", {})
    row.triangles, row.watertight = stats.get("triangles"), stats.get("watertight")
    row.stage_s = dict(record.get("timings_s", {}))


def _accuracy(row: SessionRow, accuracy: dict) -> None:
    row.median_error_m, row.f_score = accuracy.get("accuracy_median_m"), accuracy.get("f_score")


def run_graph(client, planned: Sequence[Planned], *, evaluate: bool = True, progress: bool = True
              ) -> tuple[list[SessionRow], float, int]:
    """Submit the graph, show one bar over all its tasks, and collect a row per session."""
    from distributed import as_completed

    t0 = time.perf_counter()
    graph = submit(client, planned, evaluate=evaluate)
    futures = [f for g in graph if g is not None for f in g.all()]
    session_of = {f.key: g for g in graph if g is not None for f in g.all()}
    failed: set[int] = set()
    sessions = sum(g is not None for g in graph)
    with task("batch", f"batch ({sessions} session(s))", total=len(futures), unit="task",
              enabled=progress and bool(futures)) as bar:
        for f in as_completed(futures, loop=client.loop):
            bar.advance()
            g = session_of[f.key]
            if f.status == "error" and f is not g.evaluate:
                # The session has failed: its other tasks would only take time from the rest.
                rest = [x for x in g.all() if not x.done()]
                if rest:
                    client.cancel(rest)
                failed.add(id(g))
                bar.update(failed_sessions=len(failed))
    wall = time.perf_counter() - t0
    rows = [_row(p, g) for p, g in zip(planned, graph)]
    return rows, wall, len(futures)


def run_batch(options: BatchOptions, *, client=None,
              announce: Callable[[ClusterInfo], None] | None = None) -> BatchSummary:
    """Reconstruct every session ``options`` names; returns the summary (also written to ``options.summary``).

    ``client``: an existing :class:`distributed.Client` to run on (else one is
    made from ``options.scheduler`` / ``options.workers``); ``announce`` is
    called with the cluster's description (its dashboard) before the work starts.
    """
    sessions = find_sessions(options.sessions)
    out_root = Location.of(options.out_root) if options.out_root is not None else None
    planned = plan_sessions(sessions, options.settings, out_root=out_root, force=options.force)
    settings = {"method_options": dict(options.settings.method_options), "voxel_m": options.settings.voxel_m,
                "register_views": options.settings.register_views, "out_root": options.out_root,
                "force": options.force, "evaluate": options.evaluate}
    t0 = time.perf_counter()
    if not any(p.job is not None and (not p.finished or _needs_evaluation(p, options.evaluate)) for p in planned):
        info, startup, count, wall = None, 0.0, 0, 0.0           # nothing to run: no cluster needed
        rows = [_row(p, None) for p in planned]
    elif client is not None:
        check_workers(client)
        warm_workers(client)
        info = describe(client, "given")
        startup = time.perf_counter() - t0
        if announce:
            announce(info)
        rows, wall, count = run_graph(client, planned, evaluate=options.evaluate, progress=options.progress)
    else:
        with dask_client(scheduler=options.scheduler, workers=options.workers,
                         dashboard_address=options.dashboard_address) as (made, info):
            startup = time.perf_counter() - t0
            if announce:
                announce(info)
            rows, wall, count = run_graph(made, planned, evaluate=options.evaluate, progress=options.progress)
    summary = BatchSummary(rows, info, wall, startup, count, settings)
    if options.summary is not None:
        Location.of(options.summary).write_text(json.dumps(summary.to_dict(), indent=1, default=str))
    for r in summary.failed:
        log.warning("%s failed: %s", r.name, r.reason)
    return summary


__all__ = ["BatchOptions", "BatchSummary", "ReconstructionSettings", "SessionRow", "run_batch"]
