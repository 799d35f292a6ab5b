"""What a batch has to do: the sessions named on the command line, and for each, its job or why it has none.

Arguments are session folders, demo folders (every ``*/session.json`` below
them), or glob patterns of either, local or fsspec URLs. Each session gets a
:class:`SessionJob`: where its frames are, where its results go (the session
folder, as ``scanner reconstruct`` writes them, or ``OUT_ROOT/<name>``), the
reconstruction options (those ``scanner reconstruct`` would use), and its
captured stations.

Resume rule (as for capture, where a station counts only when its record
is complete and its files match): a session counts as reconstructed when its
``reconstruction.json`` (written last) records the same options, method
options, calibration and captured stations as this run would use, and its
mesh is the one recorded (SHA-256 for local files; the size for remote ones,
where reading every mesh back would cost more than the check saves).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field, replace

from calibration.errors import ScannerError
from scanner.batch.storage import Location, has_glob, staged
from scanner.merge.register_and_fuse import ReconstructOptions
from scanner.sessions.folder import MANIFEST, Session
from scanner.sessions.reconstruct import default_options
from scanner.sessions.start import session_method

log = logging.getLogger(__name__)

#: Files every task needs to open a session.
SESSION_FILES = (MANIFEST, "calibration.json")
GROUND_TRUTH = "ground_truth/object_placed.ply"
EVALUATION = "evaluation.json"
RECORD = "reconstruction.json"


@dataclass(frozen=True)
class ReconstructionSettings:
    """The ``scanner reconstruct`` flags a batch shares (the same for every session)."""

    method_options: Mapping[str, str] = field(default_factory=dict)
    voxel_m: float | None = None
    register_views: bool = True

    def options(self, session: Session) -> ReconstructOptions:
        options = default_options(session, register_views=self.register_views)
        return options if self.voxel_m is None else replace(options, voxel_m=self.voxel_m)


@dataclass(frozen=True)
class SessionJob:
    """One session's reconstruction, as the tasks see it (small: it travels to the workers).

    Attributes
    ----------
    name : str
        Its name in the summary (and its folder under ``--out-root``).
    session, work : Location
        Its frames; where its results go.
    method : str
    independent_stations : bool
        One task per station (else one task makes all the scans).
    stations : tuple of int
        The captured stations.
    options : ReconstructOptions
    method_options : dict
    has_truth : bool
        A simulated session's ground truth is there (for the median error).
    """

    name: str
    session: Location
    work: Location
    method: str
    independent_stations: bool
    stations: tuple[int, ...]
    options: ReconstructOptions
    method_options: Mapping[str, str]
    has_truth: bool

    def station_groups(self) -> list[list[int] | None]:
        """The stations of each scan task (None: all of them, in one task)."""
        return [[i] for i in self.stations] if self.independent_stations else [None]


@dataclass(frozen=True)
class Planned:
    """A session's plan: its job, whether it is already done, or why it cannot be done."""

    name: str
    session: Location
    work: Location
    job: SessionJob | None = None
    finished: bool = False
    record: dict | None = None          # the reconstruction.json of a finished session
    evaluation: dict | None = None      # its evaluation.json, if it matches the mesh
    error: str | None = None


def find_sessions(arguments: Sequence[str]) -> list[Location]:
    """The session folders the arguments name (sessions, demo folders, glob patterns), in order, once each."""
    found: list[Location] = []
    for arg in arguments:
        candidates = _expand(arg)
        hits = []
        for c in candidates:
            if (c / MANIFEST).exists():
                hits.append(c)
            elif c.is_dir():
                hits += [m for m in (Location.of(_parent(s.url)) for s in c.glob(f"*/{MANIFEST}"))]
        if not hits:
            what = "matches no session" if has_glob(arg) else "is not a session (no session.json) nor a " \
                                                              "folder of sessions (a demo folder)"
            raise ScannerError(f"{arg} {what}; give session folders written by 'scanner scan' or "
                               f"'scanner demo', or a glob pattern of them")
        found += hits
    return list(dict.fromkeys(found))


def _parent(url: str) -> str:
    return url.rstrip("/").rsplit("/", 1)[0] if "/" in url.rstrip("/") else url


def _expand(arg: str) -> list[Location]:
    if not has_glob(arg):
        return [Location.of(arg)]
    location = Location.of(arg)
    matches = location.fs.glob(location.path)
    return [Location.of(location._url_of(m)) for m in sorted(matches)]


def names(sessions: Sequence[Location]) -> list[str]:
    """Short unique names: the last folder of each session's path, or the last two, three... until they
    differ (``demo1/scan_gray``, ``demo2/scan_gray``)."""
    parts = [[p for p in s.path.split("/") if p] or [s.url] for s in sessions]
    for k in range(1, max(len(p) for p in parts) + 1):
        out = ["/".join(p[-k:]) for p in parts]
        if len(set(out)) == len(out):
            return out
    raise ScannerError(f"two sessions have the same path in different places ({', '.join(map(str, sessions))}); "
                       f"give them separately, or without --out-root")


def plan_sessions(sessions: Sequence[Location], settings: ReconstructionSettings, *,
                  out_root: Location | None = None, force: bool = False, threads: int = 16) -> list[Planned]:
    """Each session's :class:`Planned` (read on the client, a few small files per session, in parallel)."""
    labels = names(sessions)
    works = [s if out_root is None else out_root / n for s, n in zip(sessions, labels)]
    if len(set(works)) != len(works):
        raise ScannerError("two sessions would write their results to the same folder; use --out-root")

    def one(args) -> Planned:
        name, session, work = args
        try:
            return _plan(name, session, work, settings, force)
        except ScannerError as e:
            return Planned(name, session, work, error=str(e))
    with ThreadPoolExecutor(max(1, min(threads, len(sessions)))) as pool:
        return list(pool.map(one, zip(labels, sessions, works)))


def _plan(name: str, location: Location, work: Location, settings: ReconstructionSettings,
          force: bool) -> Planned:
    with staged(location) as stage:
        stage.fetch(SESSION_FILES)
        session = Session(stage.path)
        # The station records (small): which stations are captured decides the tasks.
        stage.fetch([str(session.record_path(s.index).relative_to(session.path)) for s in session.stations])
        stations = tuple(s.index for s in session.captured_stations())
        if not stations:
            raise ScannerError(f"{location} has no captured stations; capture (or resume) the scan first")
        method = session_method(session, dict(settings.method_options))      # refuses bad options now
        options = settings.options(session)
    job = SessionJob(name, location, work, method.name, method.independent_stations, stations, options,
                     dict(settings.method_options), (location / GROUND_TRUTH).exists())
    record = None if force else finished_record(job)
    evaluation = _evaluation(work, record) if record is not None else None
    return Planned(name, location, work, job, record is not None, record, evaluation)


def _normal(value) -> object:
    return json.loads(json.dumps(value, default=str))


def finished_record(job: SessionJob) -> dict | None:
    """The session's ``reconstruction.json`` if it is done with this job's settings (the resume rule)."""
    try:
        record = json.loads((job.work / RECORD).read_text())
    except (ScannerError, ValueError):
        return None
    same = (record.get("from_stage") == "scans" and record.get("calibration") == "session"
            and record.get("options") == _normal(asdict(job.options))
            and record.get("method_options") == _normal(dict(job.method_options))
            and record.get("stations") == list(job.stations))
    if not same:
        return None
    mesh = job.work / "mesh.ply"
    if mesh.is_local:
        import hashlib
        try:
            ok = hashlib.sha256(mesh.local.read_bytes()).hexdigest() == record.get("mesh_sha256")
        except FileNotFoundError:
            ok = False
    else:
        ok = mesh.size() == record.get("mesh_bytes")
    return record if ok else None


def _evaluation(work: Location, record: dict) -> dict | None:
    try:
        evaluation = json.loads((work / EVALUATION).read_text())
    except (ScannerError, ValueError):
        return None
    return evaluation if evaluation.get("mesh_sha256") == record.get("mesh_sha256") else None
