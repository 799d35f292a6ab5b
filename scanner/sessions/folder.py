"""A scan session on disk: a manifest, the calibration, and every frame, valid at every moment.

Layout of a session folder::

    session.json            manifest (written once, last of the files that make a session)
    calibration.json        the calibration the scan used (a copy)
    rig.toml                the rig file the scan used (a copy; also inside the manifest)
    runs/run_<id>.json      one per capture run (start time, software, what it resumed)
    frames/station_NNN/     NNN_<frame>.tif (lossless: TIFF with Zstandard, or PNG in sessions made
                            before; 16-bit when the camera gives uint16; :mod:`scanner.io.frames`)
                            station.json, written after all of the station's frames
    ground_truth/           simulated rigs only: the object as placed and the true angles
                            (never read by reconstruction)
    scans/ poses.json mesh.ply reconstruction.json   written by reconstruction

Every file is written atomically (:mod:`calibration.atomic_io`), and a
station counts as captured only when its ``station.json`` exists, describes
the frames the plan asks for, and every frame file matches its SHA-256. So a
process killed at any point leaves at worst a station that is captured again,
never a file that is taken as good.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from calibration.atomic_io import write_text_atomic
from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from scanner.io.frames import decode_frame
from scanner.io.images import to_grey
from scanner.io.removed_frames import MARKER as REMOVED_MARKER
from scanner.io.removed_frames import removed_frames, removed_message
from scanner.methods.base import FrameSpec, ScanPlan, Station, StationFrames

log = logging.getLogger(__name__)

FORMAT = "scanner-session"
# 2: frames may be Zstandard TIFF (``frame_format``); version 1 sessions (PNG) are still read.
FORMAT_VERSION = 2
MANIFEST = "session.json"


@dataclass(frozen=True)
class FrameRecord:
    """What is recorded about one stored frame."""

    file: str
    name: str
    pattern: str | None
    lasers: tuple[bool, ...]
    exposure_s: float
    gain: float
    sequence: int
    timestamp_s: float
    sha256: str
    dtype: str
    shape: tuple[int, ...]
    discarded: int = 0          # frames thrown away before this one (latency, stale or dropped frames)


@dataclass(frozen=True)
class StationRecord:
    """A complete captured station (the contents of its ``station.json``)."""

    index: int
    target_deg: float
    angle_deg: float            # reported by the turntable after the move
    frames: tuple[FrameRecord, ...]
    run: str                    # the capture run that took it
    captured: str
    events: tuple[str, ...] = ()  # what went wrong and was recovered (recaptured frames, retried moves)
    timings_s: dict = field(default_factory=dict)

    def to_json(self) -> str:
        return json.dumps(asdict(self), indent=1)

    def check(self) -> None:
        """Raise ValueError if a field holds what no capture writes (names that are not plain file names, ...)."""
        for f in self.frames:
            if not (isinstance(f.file, str) and f.file and Path(f.file).name == f.file and f.file not in (".", "..")):
                raise ValueError(f"frame file {f.file!r} is not a file name in the station's folder")
            if not isinstance(f.name, str) or not isinstance(f.sha256, str):
                raise ValueError(f"frame {f.name!r}: name and sha256 must be strings")
        if not isinstance(self.run, str) or not np.isfinite([self.target_deg, self.angle_deg]).all():
            raise ValueError("run must be a string and the angles finite numbers")

    @classmethod
    def from_dict(cls, d: dict) -> StationRecord:
        frames = tuple(FrameRecord(**{**f, "lasers": tuple(f["lasers"]), "shape": tuple(f["shape"])})
                       for f in d["frames"])
        return cls(int(d["index"]), float(d["target_deg"]), float(d["angle_deg"]), frames, d["run"],
                   d["captured"], tuple(d.get("events", ())), dict(d.get("timings_s", {})))


@dataclass(frozen=True)
class Manifest:
    """The session's manifest (``session.json``).

    ``devices`` and ``software`` describe what was used (free-form records);
    everything that decides what is captured is typed.
    """

    created: str
    software: dict
    rig_file: str               # where the rig file was (absolute); its text is ``rig_text``
    rig_text: str
    devices: dict
    calibration_sha256: str
    method: str
    method_options: dict        # capture options of the method
    plan: ScanPlan
    stations: tuple[Station, ...]
    projector_size: tuple[int, int] | None
    camera_size: tuple[int, int]
    working_radius_m: float
    working_height_m: float
    turntable_repeatability_deg: float | None = None
    frame_format: str = "png"   # how the frames are stored (scanner.io.frames); "png" in version 1

    def check(self) -> None:
        """Raise ValueError (or ScannerError) if the manifest holds what no capture writes."""
        if not all(isinstance(v, dict) for v in (self.software, self.devices, self.method_options)):
            raise ValueError("software, devices and method_options must be objects")
        if not all(isinstance(v, str) for v in (self.created, self.rig_file, self.rig_text, self.method,
                                                 self.calibration_sha256)):
            raise ValueError("created, rig_file, rig_text, method and calibration_sha256 must be strings")
        sizes = [self.camera_size] + ([self.projector_size] if self.projector_size is not None else [])
        if any(not 1 <= v <= 1_000_000 for size in sizes for v in size):
            raise ValueError(f"image sizes must be positive, got {sizes}")
        numbers = [self.working_radius_m, self.working_height_m]
        if not (np.isfinite(numbers).all() and min(numbers) > 0):
            raise ValueError("working_radius_m and working_height_m must be positive numbers")
        if [s.index for s in self.stations] != list(range(len(self.stations))) or not self.stations:
            raise ValueError("stations must be numbered 0, 1, 2, ... in order")
        for s in self.stations:
            if not np.isfinite(s.angle_deg):
                raise ValueError(f"station {s.index} has an angle that is not finite")
            for f in s.frames:
                if not isinstance(f.name, str) or not isinstance(f.pattern, (str, type(None))):
                    raise ValueError(f"station {s.index}: frame names and patterns must be strings")
        from scanner.methods import method_class
        method_class(self.method).with_options(dict(self.method_options))   # unknown methods or options

    def to_dict(self) -> dict:
        d = asdict(self)
        d["plan"] = self.plan.to_dict()
        return {"format": FORMAT, "version": FORMAT_VERSION, **d}

    @classmethod
    def from_dict(cls, d: dict) -> Manifest:
        if d.get("format") != FORMAT:
            raise ScannerError(f"not a scan session manifest (format {d.get('format')!r})")
        if int(d.get("version", 0)) > FORMAT_VERSION:
            raise ScannerError(f"session format {d['version']} is newer than this program understands "
                               f"({FORMAT_VERSION}); upgrade scanner")
        stations = tuple(Station(int(s["index"]), float(s["angle_deg"]),
                                 tuple(FrameSpec(f["name"], f["pattern"], tuple(f["lasers"]), f["exposure_s"],
                                                 bool(f.get("colour", False)), f.get("camera", "camera"))
                                       for f in s["frames"])) for s in d["stations"])
        ps = d.get("projector_size")
        return cls(d["created"], d["software"], d["rig_file"], d["rig_text"], d["devices"],
                   d["calibration_sha256"], d["method"], d["method_options"], ScanPlan.from_dict(d["plan"]),
                   stations, None if ps is None else (int(ps[0]), int(ps[1])),
                   (int(d["camera_size"][0]), int(d["camera_size"][1])), float(d["working_radius_m"]),
                   float(d["working_height_m"]), d.get("turntable_repeatability_deg"),
                   str(d.get("frame_format", "png")))


def sessions_inside(folder: Path) -> list[Path]:
    """The session folders directly inside ``folder`` (a demo folder has one per method), sorted."""
    try:
        return sorted(p for p in Path(folder).iterdir() if (p / MANIFEST).is_file())
    except OSError:
        return []


def file_sha256(path: Path) -> str | None:
    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except FileNotFoundError:
        return None


class Session:
    """An existing session folder; implements :class:`scanner.methods.base.SessionReader`."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        manifest = self.path / MANIFEST
        if not manifest.is_file():
            inside = sessions_inside(self.path)
            if inside:      # e.g. a demo folder, which holds one session per method
                raise ScannerError(f"{self.path} is not a scan session but holds {len(inside)}: "
                                   f"{', '.join(str(p) for p in inside)}; give one of them, e.g. "
                                   f"'scanner reconstruct {inside[0]}'")
            raise ScannerError(f"{self.path} is not a scan session (no {MANIFEST}); start one with "
                               f"'scanner scan --rig RIG.toml --out {self.path}'")
        try:
            d = json.loads(manifest.read_text(encoding="utf-8"))
            if not isinstance(d, dict):
                raise TypeError(f"it holds a JSON {type(d).__name__}, not an object")
            self.manifest = Manifest.from_dict(d)
            self.manifest.check()
        except ScannerError as e:
            raise ScannerError(f"{manifest}: {e}") from None
        except (ValueError, KeyError, TypeError, AttributeError, IndexError, OverflowError) as e:
            raise ScannerError(f"{manifest} is damaged ({type(e).__name__}: {e}); the frames are still there, but "
                               f"the session cannot be used without it") from None
        cal = self.path / "calibration.json"
        if file_sha256(cal) != self.manifest.calibration_sha256:
            raise ScannerError(f"{cal} is missing or was changed since the scan; restore it (the rig's "
                               f"calibration file as it was) to use this session")
        self.calibration = RigCalibration.load(cal)

    @classmethod
    def create(cls, path: str | os.PathLike, manifest: Manifest, calibration: RigCalibration) -> Session:
        """Write a new session's calibration, rig file and manifest (in that order: the manifest marks it)."""
        path = Path(path)
        if (path / MANIFEST).exists():
            raise ScannerError(f"{path} already holds a session; resume it with 'scanner scan --resume {path}' "
                               f"or choose another --out folder")
        if path.exists() and not path.is_dir():
            raise ScannerError(f"{path} exists and is not a folder; choose another --out")
        leftovers = set(os.listdir(path)) - {"calibration.json", "rig.toml"} if path.exists() else set()
        if leftovers:
            raise ScannerError(f"{path} is not empty ({', '.join(sorted(leftovers)[:3])}...); "
                               f"choose a new or empty --out folder")
        calibration.save(path / "calibration.json")
        write_text_atomic(path / "rig.toml", manifest.rig_text)
        cal_sha = file_sha256(path / "calibration.json")
        manifest = dataclasses.replace(manifest, calibration_sha256=cal_sha)
        write_text_atomic(path / MANIFEST, json.dumps(manifest.to_dict(), indent=1, default=str))
        return cls(path)

    # --- layout ---------------------------------------------------------------------------------
    def station_dir(self, index: int) -> Path:
        return self.path / "frames" / f"station_{index:03d}"

    def record_path(self, index: int) -> Path:
        return self.station_dir(index) / "station.json"

    @property
    def stations(self) -> tuple[Station, ...]:
        return self.manifest.stations

    @property
    def projector_size(self) -> tuple[int, int] | None:
        return self.manifest.projector_size

    # --- station records -------------------------------------------------------------------------
    def read_record(self, index: int) -> StationRecord | None:
        """The station's record if it parses, else None (not checked against the files)."""
        try:
            record = StationRecord.from_dict(json.loads(self.record_path(index).read_text(encoding="utf-8")))
            record.check()
            return record
        except FileNotFoundError:
            return None
        except (ValueError, KeyError, TypeError, AttributeError, IndexError, OverflowError) as e:
            log.warning("station %d: unreadable record (%s); it will be captured again", index, e)
            return None

    def record_problems(self, index: int, *, verify: bool = True) -> list[str]:
        """Why station ``index`` does not count as captured (empty: it is complete and intact)."""
        rec = self.read_record(index)
        if rec is None:
            return ["no station record"]
        station = self.stations[index]
        problems = []
        if rec.index != index:
            problems.append(f"record says station {rec.index}")
        if [f.name for f in rec.frames] != [f.name for f in station.frames]:
            problems.append("its frames are not the ones the plan asks for")
        if verify:
            folder = self.station_dir(index)
            removed = removed_frames(folder)        # deleted on purpose after reconstruction
            kept = [f for f in rec.frames if f.file not in removed]
            with ThreadPoolExecutor(min(4, os.cpu_count() or 1)) as pool:
                sums = list(pool.map(lambda f: file_sha256(folder / f.file), kept))
            for f, s in zip(kept, sums):
                if s != f.sha256:
                    problems.append(f"{f.file} is {'missing' if s is None else 'changed'}")
        return problems

    def completed_record(self, index: int, *, verify: bool = True) -> StationRecord | None:
        return None if self.record_problems(index, verify=verify) else self.read_record(index)

    def write_record(self, record: StationRecord) -> None:
        write_text_atomic(self.record_path(record.index), record.to_json())

    def completed_indices(self, *, verify: bool = True) -> list[int]:
        return [s.index for s in self.stations if not self.record_problems(s.index, verify=verify)]

    # --- SessionReader -------------------------------------------------------------------------
    def captured_stations(self) -> list[StationFrames]:
        out = []
        missing = []
        for s in self.stations:
            rec = self.completed_record(s.index, verify=False)
            if rec is None:
                missing.append(s.index)
            else:
                out.append(StationFrames(rec.index, rec.angle_deg, tuple(f.name for f in rec.frames)))
        if missing:
            log.warning("stations %s are not captured; reconstructing from the other %d", missing, len(out))
        return out

    def load_frames(self, index: int, names: Sequence[str]) -> np.ndarray:
        rec = self.read_record(index)
        if rec is None:
            raise ScannerError(f"station {index} is not captured; resume the scan with "
                               f"'scanner scan --resume {self.path}'")
        by_name = {f.name: f for f in rec.frames}
        unknown = [n for n in names if n not in by_name]
        if unknown:
            raise ScannerError(f"station {index} has no frames {unknown}; it was captured with other settings")
        folder = self.station_dir(index)

        def read(f: FrameRecord) -> np.ndarray:
            path = folder / f.file
            if not path.exists() and (why := removed_message(path)):
                raise ScannerError(f"{why}; reconstruct from the range scans ('scanner reconstruct {self.path} "
                                   f"--from-stage poses'), or scan again keeping them (--keep-frames all)")
            data = path.read_bytes() if path.exists() else b""
            if hashlib.sha256(data).hexdigest() != f.sha256:
                raise ScannerError(f"frame {path} is missing or does not match its checksum; recapture the "
                                   f"station: delete {folder / 'station.json'} and run "
                                   f"'scanner scan --resume {self.path}'")
            try:
                img = decode_frame(data, f.file) if data else None
            except ScannerError:
                img = None
            if img is None or img.size == 0 or img.dtype not in (np.uint8, np.uint16):
                raise ScannerError(f"frame {path} matches its checksum but is not a readable 8- or 16-bit image; "
                                   f"recapture the station: delete {folder / 'station.json'} and run "
                                   f"'scanner scan --resume {self.path}'")
            return img

        with ThreadPoolExecutor(min(4, os.cpu_count() or 1)) as pool:
            images = list(pool.map(read, [by_name[n] for n in names]))
        if len({im.ndim for im in images}) > 1:     # frames kept in colour among grey ones: all grey
            images = [to_grey(im) for im in images]
        shapes = {im.shape for im in images}
        if len(shapes) != 1:
            raise ScannerError(f"the frames of station {index} differ in size {sorted(shapes)}; recapture it")
        return np.stack(images)

    @property
    def frames_removed(self) -> bool:
        """Some station's frames were removed on purpose (``--keep-frames``): the scans stage cannot rerun."""
        return any((self.station_dir(s.index) / REMOVED_MARKER).exists() for s in self.stations)

    def write_run(self, run: str, *, captured: list[int], skipped: list[int]) -> None:
        """Record a capture run: when, with what software, which stations it set out to capture."""
        from scanner import __version__
        write_text_atomic(self.path / "runs" / f"run_{run}.json", json.dumps(
            {"run": run, "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "software": f"scanner {__version__}",
             "pid": os.getpid(), "to_capture": captured, "already_captured": skipped}, indent=1))

    def validate(self) -> list[str]:
        """Every problem of the session's completed-looking stations (empty: all records are intact)."""
        problems = []
        for s in self.stations:
            if self.read_record(s.index) is not None:
                problems += [f"station {s.index}: {p}" for p in self.record_problems(s.index)]
        return problems
