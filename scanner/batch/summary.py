"""The end of a batch: one row per session (what happened, how long, how accurate, why not) and a JSON of it."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from scanner.batch.cluster import ClusterInfo

DONE, SKIPPED, FAILED = "reconstructed", "skipped", "failed"


@dataclass
class SessionRow:
    """One session of a batch.

    Attributes
    ----------
    name, session, out : str
        Its name, where its frames are, where its results are.
    status : {"reconstructed", "skipped", "failed"}
        Skipped: already reconstructed with these settings (the resume rule).
    method : str or None
    views : int or None
        Range scans fused.
    points, triangles : int or None
    watertight : bool or None
    median_error_m : float or None
        Median distance of the mesh to the ground truth, where the session has one.
    f_score : float or None
    cpu_s : float
        CPU seconds of this run's tasks for the session (0 when skipped).
    wall_s : float
        From its first task's start to its last task's end.
    stage_cpu_s : dict
        CPU seconds by kind of task (``scans``, ``register_fuse``, ``evaluate``).
    task_cpu_s : dict
        The same, task by task (a list per kind, in the graph's order).
    stage_s : dict
        The stages' own timings (``registration``, ``fusion_meshing``, and the per-view steps' totals).
    tasks : list of dict
        This run's tasks: ``kind``, ``worker`` (host:pid:thread), ``started`` (Unix time), ``wall_s``,
        ``cpu_s``.
    reason : str or None
        Why it failed (or why it has no median error).
    """

    name: str
    session: str
    out: str
    status: str
    method: str | None = None
    views: int | None = None
    points: int | None = None
    triangles: int | None = None
    watertight: bool | None = None
    median_error_m: float | None = None
    f_score: float | None = None
    cpu_s: float = 0.0
    wall_s: float = 0.0
    stage_cpu_s: dict = field(default_factory=dict)
    task_cpu_s: dict = field(default_factory=dict)
    stage_s: dict = field(default_factory=dict)
    tasks: list = field(default_factory=list)
    reason: str | None = None


@dataclass
class BatchSummary:
    """A whole batch."""

    rows: list[SessionRow]
    cluster: ClusterInfo | None
    wall_s: float               # from the first task submitted to the last one done
    startup_s: float            # connecting to (or starting) the cluster
    tasks: int
    settings: dict

    def count(self, status: str) -> int:
        return sum(r.status == status for r in self.rows)

    @property
    def failed(self) -> list[SessionRow]:
        return [r for r in self.rows if r.status == FAILED]

    def worker_busy_s(self) -> dict[str, float]:
        """Seconds each worker thread (host:pid:thread) spent running this batch's tasks (the rest of
        ``wall_s`` it was idle: waiting for a task whose inputs were not ready, or for the scheduler)."""
        busy: dict[str, float] = {}
        for r in self.rows:
            for t in r.tasks:
                busy[t["worker"]] = busy.get(t["worker"], 0.0) + t["wall_s"]
        return busy

    def to_dict(self) -> dict:
        return {"sessions": len(self.rows), "reconstructed": self.count(DONE), "skipped": self.count(SKIPPED),
                "failed": self.count(FAILED), "wall_s": self.wall_s, "startup_s": self.startup_s,
                "tasks": self.tasks, "cpu_s": sum(r.cpu_s for r in self.rows),
                "worker_busy_s": self.worker_busy_s(),
                "cluster": None if self.cluster is None else asdict(self.cluster), "settings": self.settings,
                "rows": [asdict(r) for r in self.rows]}

    def table(self) -> str:
        """The summary as a text table (one line a session) and a totals line."""
        def f(value, fmt: str) -> str:
            return "-" if value is None else format(value, fmt)
        width = max([7] + [len(r.name) for r in self.rows])
        header = (f"{'session':<{width}} {'status':<13} {'views':>5} {'points':>8} {'triangles':>9} "
                  f"{'closed':>6} {'median mm':>9} {'cpu s':>6} {'wall s':>6}  reason")
        lines = [header]
        for r in self.rows:
            closed = "-" if r.watertight is None else "yes" if r.watertight else "no"
            median = None if r.median_error_m is None else r.median_error_m * 1000
            lines.append(f"{r.name:<{width}} {r.status:<13} {f(r.views, 'd'):>5} {f(r.points, 'd'):>8} "
                         f"{f(r.triangles, 'd'):>9} {closed:>6} {f(median, '.4f'):>9} {r.cpu_s:>6.1f} "
                         f"{r.wall_s:>6.1f}  {r.reason or ''}".rstrip())
        where = "" if self.cluster is None else \
            f" on {self.cluster.workers} worker(s) ({self.cluster.kind}, {self.cluster.address})"
        lines.append(f"{len(self.rows)} session(s): {self.count(DONE)} reconstructed, {self.count(SKIPPED)} "
                     f"skipped, {self.count(FAILED)} failed; {self.tasks} tasks in {self.wall_s:.1f} s{where}")
        return "\n".join(lines)
