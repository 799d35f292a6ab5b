"""Rig files: a scanner's devices, calibration and scan plan in one TOML file.

::

    calibration = "my-rig-calibration.json"   # relative to this file; optional for sim/OAK
    [camera]     backend = "opencv" | "oak" | "sim", then the backend's settings
    [right_camera]  a stereo pair's second camera (same backends; "sim": stereo = true in [sim.options])
    [projector]  backend = "window" | "sim", ...
    [turntable]  backend = "horus" | "fabscan" | "sim", port = "/dev/ttyUSB0" | "sim-horus://default", ...
    [laser]      backend = ..., same port as the turntable: the same board drives both
    [scan]       method, views or angles_deg, exposures_s, working volume, [scan.options]
    [faults]     the fields of scanner.sessions.capture.FaultPolicy
    [timing]     how fast the rig captures: projector_rate_hz, projector_latency_s, turntable_speed_deg_s,
                 turntable_settle_s (TimingSection; the capture time a station implies)
    [sim]        object, up, seed, camera_width, profile, [sim.options]: used when any backend is "sim"

A device's settings are the keyword arguments of its driver class (checked
against the class's signature when its module can be imported). Real drivers
are imported only when the rig is built, so a missing optional dependency
(pygame, depthai) only matters to rigs that use it. Every ``sim`` device comes
from one :func:`drivers.registry.open_rig` ``("sim", ...)`` call, so they share
one simulated world; a real serial driver given a ``sim-horus://NAME`` or
``sim-fabscan://NAME`` port talks to the firmware emulator bound to that
world (``serial_name=NAME``).
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import logging
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from drivers.rig import Rig
from scanner.methods.base import ScanPlan, parse_options
from scanner.sessions.capture import FaultPolicy

log = logging.getLogger(__name__)

#: role -> backend -> "module:Class" (None: the simulated rig provides it).
BACKENDS: dict[str, dict[str, str | None]] = {
    "camera": {"opencv": "drivers.opencv_camera:OpenCVCamera", "oak": "drivers.oak.camera:OakCamera",
               "sim": None},
    "right_camera": {"opencv": "drivers.opencv_camera:OpenCVCamera", "oak": "drivers.oak.camera:OakCamera",
                     "sim": None},
    "projector": {"window": "drivers.projector_window:WindowProjector", "sim": None},
    "turntable": {"horus": "drivers.serial_boards.horus:HorusBoard", "fabscan": "drivers.serial_boards.fabscan:FabScanBoard", "sim": None},
    "laser": {"horus": "drivers.serial_boards.horus:HorusBoard", "fabscan": "drivers.serial_boards.fabscan:FabScanBoard", "sim": None},
}
#: Backends that are boards with ``.turntable`` and ``.laser`` on one connection.
BOARDS = ("horus", "fabscan")
TOP_KEYS = ("name", "description", "calibration", *BACKENDS, "scan", "faults", "timing", "sim")


@dataclass(frozen=True)
class DeviceSpec:
    """One device section: its backend and the driver's keyword arguments."""

    role: str
    backend: str
    settings: tuple[tuple[str, Any], ...] = ()

    @property
    def kwargs(self) -> dict[str, Any]:
        return dict(self.settings)

    @property
    def port(self) -> str | None:
        return self.kwargs.get("port")


@dataclass(frozen=True)
class ScanSection:
    """The ``[scan]`` section."""

    method: str = "gray"
    views: int | None = None
    angles_deg: tuple[float, ...] | None = None
    start_deg: float = 0.0
    exposures_s: tuple[float, ...] = ()
    working_radius_m: float | None = None
    working_height_m: float | None = None
    turntable_repeatability_deg: float | None = None
    options: tuple[tuple[str, Any], ...] = ()

    def plan(self, *, views: int | None = None) -> ScanPlan:
        """The scan plan; ``views`` (from the command line) replaces the file's."""
        if views is None and self.angles_deg is not None:
            return ScanPlan(self.angles_deg, self.exposures_s)
        n = views if views is not None else self.views if self.views is not None else 16
        try:
            return ScanPlan.evenly(n, start_deg=self.start_deg, exposures_s=self.exposures_s)
        except ValueError as e:
            raise ScannerError(f"[scan] of the rig file: {e}") from None


@dataclass(frozen=True)
class TimingSection:
    """The ``[timing]`` section: how long the rig takes to capture a station.

    Defaults are those of a typical desktop rig (and of the simulated one): a
    projector refreshed at 60 Hz, its image showing two frames (33 ms) after it
    is sent, one camera frame per pattern, and a stepper turntable turning at
    30 deg/s that settles for 0.2 s. With them a 16-station Gray-code scan (42
    patterns, 22.5 deg steps) takes 0.70 + 0.03 + 0.75 + 0.2 = 1.68 s a station.

    Attributes
    ----------
    projector_rate_hz : float
        Patterns shown (and frames taken) per second.
    projector_latency_s : float
        Delay from sending a pattern to the projector showing it (once per station: the
        patterns follow each other at the projector's rate).
    turntable_speed_deg_s : float
    turntable_settle_s : float
        Wait after a move before the first frame.
    """

    projector_rate_hz: float = 60.0
    projector_latency_s: float = 2 / 60
    turntable_speed_deg_s: float = 30.0
    turntable_settle_s: float = 0.2

    def __post_init__(self) -> None:
        for name in ("projector_rate_hz", "turntable_speed_deg_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("projector_latency_s", "turntable_settle_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must not be negative, got {getattr(self, name)}")

    def station_s(self, frames: int, step_deg: float) -> float:
        """Capture time of a station of ``frames`` frames reached by a ``step_deg`` turn."""
        return (frames / self.projector_rate_hz + self.projector_latency_s
                + abs(step_deg) / self.turntable_speed_deg_s + self.turntable_settle_s)


def rig_timing(rig_file: RigFile, description: dict | None = None) -> TimingSection:
    """The rig's timing: the rig file's ``[timing]``, else what the rig's devices state (a simulated
    rig's ``description["timing"]``), else :class:`TimingSection`'s defaults."""
    if "timing" in tomllib.loads(rig_file.text) or not (description or {}).get("timing"):
        return rig_file.timing
    return TimingSection(**{k: float(v) for k, v in description["timing"].items()
                            if k in TimingSection.__dataclass_fields__})


@dataclass(frozen=True)
class SimSection:
    """The ``[sim]`` section: the simulated world's object and settings.

    ``profile`` names a rig profile of the simulator (``ideal``, ``realistic``, ``harsh``; None:
    the simulator's default, ideal); ``[sim.options]`` change single settings on top of it.
    """

    object: Path | None = None
    up: str = "z"
    seed: int = 0
    camera_width: int | None = None
    profile: str | None = None
    options: tuple[tuple[str, Any], ...] = ()


@dataclass(frozen=True)
class RigFile:
    """A parsed rig file (paths resolved against its folder)."""

    path: Path
    text: str
    camera: DeviceSpec
    projector: DeviceSpec | None = None
    turntable: DeviceSpec | None = None
    laser: DeviceSpec | None = None
    right_camera: DeviceSpec | None = None
    calibration: Path | None = None
    scan: ScanSection = ScanSection()
    faults: FaultPolicy = field(default_factory=FaultPolicy)
    sim: SimSection | None = None
    name: str = ""
    timing: TimingSection = TimingSection()

    def devices(self) -> list[DeviceSpec]:
        return [d for d in (self.camera, self.right_camera, self.projector, self.turntable, self.laser)
                if d is not None]

    @property
    def uses_sim(self) -> bool:
        return any(d.backend == "sim" for d in self.devices())


def load_rig_file(path: str | Path) -> RigFile:
    """Read and check a rig file."""
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ScannerError(f"rig file {path} does not exist; see examples/*.toml for rig files") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ScannerError(f"cannot read rig file {path} ({e}); it must be a UTF-8 TOML text file") from None
    return parse_rig_file(text, path=path.resolve())


def parse_rig_file(text: str, *, path: Path) -> RigFile:
    """Parse rig-file ``text``; relative paths are relative to ``path``'s folder.

    Every problem is a :class:`ScannerError` that names the file.
    """
    try:
        return _parse_rig_file(text, path=path)
    except ScannerError as e:
        if path.name in str(e):
            raise
        raise ScannerError(f"{path.name}: {e}") from None
    except (TypeError, ValueError, OverflowError) as e:      # a value of a type no section expects
        raise ScannerError(f"{path.name}: {type(e).__name__}: {e}; see examples/*.toml for rig files") from None


def _parse_rig_file(text: str, *, path: Path) -> RigFile:
    where = path.name
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScannerError(f"{where} is not valid TOML: {e}") from None
    _check_keys(data, TOP_KEYS, where)
    base = path.parent
    devices = {role: _device(role, data[role], where) for role in BACKENDS if role in data}
    if "camera" not in devices:
        raise ScannerError(f"{where} has no [camera] section; every rig needs a camera")
    scan = _section(ScanSection, data.get("scan", {}), f"[scan] of {where}",
                    tables={"options"}, tuples={"angles_deg", "exposures_s"})
    faults = _section(FaultPolicy, data.get("faults", {}), f"[faults] of {where}")
    sim = None
    if "sim" in data or any(d.backend == "sim" for d in devices.values()):
        sim = _section(SimSection, data.get("sim", {}), f"[sim] of {where}", tables={"options"})
        if sim.object is not None:
            sim = dataclasses.replace(sim, object=(base / sim.object).resolve())
    calibration = data.get("calibration")
    if calibration is not None and not isinstance(calibration, str):
        raise ScannerError(f"calibration in {where} must be a file name (a string)")
    if not isinstance(data.get("name", ""), str):
        raise ScannerError(f"name in {where} must be a string")
    try:
        timing = _section(TimingSection, data.get("timing", {}), f"[timing] of {where}")
    except (TypeError, ValueError) as e:
        raise ScannerError(f"[timing] of {where}: {e}") from None
    rig = RigFile(path, text, devices["camera"], devices.get("projector"), devices.get("turntable"),
                  devices.get("laser"), devices.get("right_camera"),
                  None if calibration is None else (base / calibration).resolve(), scan, faults, sim,
                  data.get("name", ""), timing)
    from scanner.methods import method_class
    method_class(scan.method).with_options(dict(scan.options))   # unknown methods and options fail here
    try:
        scan.plan()
    except ValueError as e:
        raise ScannerError(f"[scan] of {where}: {e}") from None
    return rig


def _check_keys(table: dict, valid, where: str) -> None:
    unknown = sorted(set(table) - set(valid))
    if unknown:
        raise ScannerError(f"unknown key(s) {', '.join(unknown)} in {where}; valid keys: {', '.join(valid)}")


def _device(role: str, table: Any, where: str) -> DeviceSpec:
    if not isinstance(table, dict):
        raise ScannerError(f"{role} in {where} must be a table: [{role}] with backend = ...")
    backends = BACKENDS[role]
    backend = table.get("backend")
    if not isinstance(backend, str) or backend not in backends:
        raise ScannerError(f"[{role}] of {where}: backend {backend!r} is not one of {', '.join(backends)}")
    settings = {k: v for k, v in table.items() if k != "backend"}
    target = backends[backend]
    if target is None:
        if settings:
            raise ScannerError(f"[{role}] of {where}: the sim {role} takes no settings "
                               f"({', '.join(settings)}); set the simulated rig in [sim] / [sim.options]")
    else:
        valid = _driver_parameters(target)
        if valid is not None:
            extra = {"port"} if backend in BOARDS else set()
            _check_keys(settings, sorted(valid | extra), f"[{role}] ({backend}) of {where}")
    return DeviceSpec(role, backend, tuple(settings.items()))


def _driver_parameters(target: str) -> set[str] | None:
    """The keyword parameters of a driver class, or None if its module cannot be imported here."""
    try:
        cls = _import(target)
    except ScannerError as e:
        log.debug("not checking settings: %s", e)
        return None
    params = inspect.signature(cls).parameters.values()
    return {p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}


def _import(target: str):
    module, _, name = target.partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as e:
        raise ScannerError(f"the driver {target} is not available ({e}); install what it needs or use "
                           f"another backend") from None


def _section(cls: type, table: Any, where: str, *, tables: set[str] = frozenset(), tuples: set[str] = frozenset()):
    if not isinstance(table, dict):
        raise ScannerError(f"{where} must be a table")
    values = {}
    for k, v in table.items():
        if k in tables:
            if not isinstance(v, dict):
                raise ScannerError(f"{k} in {where} must be a table ([...{k}])")
            v = tuple(v.items())
        elif k in tuples:
            try:
                if not isinstance(v, list) or any(isinstance(x, bool) for x in v):
                    raise TypeError
                v = tuple(float(x) for x in v)
            except (TypeError, ValueError):
                raise ScannerError(f"{k} in {where} must be a list of numbers, e.g. {k} = [0.01, 0.04]") from None
        elif isinstance(v, (list, dict)):
            raise ScannerError(f"{k} in {where} must be a single value")
        values[k] = v
    obj = parse_options(cls, {k: v for k, v in values.items() if k not in tables | tuples}, what=where)
    rest = {k: v for k, v in values.items() if k in tables | tuples}
    return dataclasses.replace(obj, **rest) if rest else obj


# --- building the rig ---------------------------------------------------------------------------------
def build_rig(rig_file: RigFile) -> Rig:
    """The rig's devices (not opened); ``calibration`` is the rig file's, else the simulator's, else None
    (see :func:`scanner.sessions.start.start_scan` for cameras with a factory calibration)."""
    sim_rig = _open_sim(rig_file) if rig_file.uses_sim else None
    boards: dict[tuple[str, str | None], Any] = {}
    devices: dict[str, Any] = {}
    for spec in rig_file.devices():
        if spec.backend == "sim":
            if spec.role == "right_camera":
                if "right" not in sim_rig.cameras:
                    raise ScannerError(f"[right_camera] of {rig_file.path.name} is the simulated rig's second "
                                       f"camera: set stereo = true in [sim.options]")
                devices[spec.role] = sim_rig.cameras["right"]
            else:
                devices[spec.role] = getattr(sim_rig, spec.role)
            continue
        cls = _import(BACKENDS[spec.role][spec.backend])
        check = getattr(cls, "check_available", None)      # an optional library (depthai, pygame) is missing
        if check is not None:
            try:
                check()
            except ScannerError as e:
                raise ScannerError(f"[{spec.role}] of {rig_file.path.name}: the {spec.backend} backend is not "
                                   f"available here: {e}") from None
        try:
            if spec.backend in BOARDS:
                key = (spec.backend, spec.port)
                if key not in boards:
                    boards[key] = cls(**spec.kwargs)
                elif set(spec.kwargs) - {"port"}:
                    raise ScannerError(f"[{spec.role}] of {rig_file.path.name} shares the {spec.backend} board "
                                       f"on {spec.port} with another section: put the board's settings "
                                       f"({', '.join(sorted(set(spec.kwargs) - {'port'}))}) in the first one "
                                       f"([turntable]) and only backend and port here")
                devices[spec.role] = getattr(boards[key], spec.role)
            else:
                devices[spec.role] = cls(**spec.kwargs)
        except (TypeError, ValueError) as e:
            raise ScannerError(f"[{spec.role}] of {rig_file.path.name}: bad settings for the {spec.backend} "
                               f"driver: {e}") from None
    # The rig file's calibration, else the simulator's; a camera's factory calibration (an OAK's) can
    # only be read once it is open, which start_scan does.
    calibration = sim_rig.calibration if sim_rig is not None else None
    if rig_file.calibration is not None:
        calibration = RigCalibration.load(rig_file.calibration)
    description = dict(sim_rig.description) if sim_rig is not None else {}
    return Rig(camera=devices["camera"], projector=devices.get("projector"), turntable=devices.get("turntable"),
               laser=devices.get("laser"), calibration=calibration,
               ground_truth=None if sim_rig is None else sim_rig.ground_truth, description=description,
               cameras={"right": devices["right_camera"]} if "right_camera" in devices else {},
               operator=None if sim_rig is None else sim_rig.operator)


def _open_sim(rig_file: RigFile) -> Rig:
    from drivers.registry import open_rig

    sim = rig_file.sim or SimSection()
    kwargs: dict[str, Any] = {"object_path": sim.object, "up": sim.up, "seed": sim.seed,
                              "camera_width": sim.camera_width, **dict(sim.options)}
    if sim.profile is not None:
        kwargs["profile"] = sim.profile
    names = {p.split("://", 1)[1].split("?", 1)[0] or "default"
             for p in (d.port for d in rig_file.devices() if d.port) if p.startswith("sim-")}
    if len(names) > 1:
        raise ScannerError(f"{rig_file.path.name}: the emulated boards name different worlds {sorted(names)}; "
                           f"use one name in every sim-*:// port")
    if names:
        kwargs["serial_name"] = names.pop()
    try:
        return open_rig("sim", **kwargs)
    except ScannerError as e:
        if "serial_name" in kwargs and "serial_name" in str(e):
            raise ScannerError("this version of the simulated rig cannot bind its world to a firmware emulator "
                               "(no serial_name option); use a rig file with backend = \"sim\" for the "
                               "turntable") from None
        raise
    except TypeError as e:
        raise ScannerError(f"[sim] of {rig_file.path.name}: {e}") from None
