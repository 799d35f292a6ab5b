"""What a scan method is: it decides what to capture, and turns captured frames into range scans.

A session captures generically (:mod:`scanner.sessions.capture`): it moves the
turntable to each :class:`Station`, and there takes each :class:`FrameSpec`
(a projector pattern, laser states, an exposure). The method says which
stations and frames there are (:meth:`ScanMethod.stations`), draws its
patterns (:meth:`ScanMethod.pattern_image`), and later reads the frames back
through a :class:`SessionReader` to produce range scans
(:meth:`ScanMethod.range_scans`): structured light one per station, a laser
sweep one per group of stations.

Options are a frozen dataclass per method. Those that change what is captured
are listed in ``capture_options``: a session stores them and refuses to be
resumed or reconstructed with other values; the others may change at
reconstruction time (``scanner reconstruct --method-option NAME=VALUE``).
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from abc import ABC, abstractmethod
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol

import numpy as np

from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from scanner.geometry.range_scan import RangeScan
from scanner.geometry.surface_colour import with_surface_colour
from scanner.geometry.working_volume import WorkingVolume


@dataclass(frozen=True)
class FrameSpec:
    """One frame to take at a station.

    Attributes
    ----------
    name : str
        Unique within the station; also names the file (``NNN_<name>.png``).
    pattern : str or None
        The projector pattern id (drawn by :meth:`ScanMethod.pattern_image`);
        None: the projector is dark.
    lasers : tuple of bool
        Laser ``i`` on when ``lasers[i]``; lasers beyond the tuple are off.
    exposure_s : float or None
        Exposure for this frame; None: the camera's configured exposure.
    colour : bool
        Store this frame in colour when the camera gives colour (e.g. the white frame, which
        colours the mesh); other frames of a method that is not ``colour`` are stored grey.
    camera : str
        Which camera takes it: ``"camera"`` (the main one) or a name of ``Rig.cameras``
        (e.g. ``"right"``, the second camera of a stereo pair).
    """

    name: str
    pattern: str | None = None
    lasers: tuple[bool, ...] = ()
    exposure_s: float | None = None
    colour: bool = False
    camera: str = "camera"


@dataclass(frozen=True)
class Station:
    """One turntable position and the frames taken there."""

    index: int
    angle_deg: float
    frames: tuple[FrameSpec, ...]

    def __post_init__(self) -> None:
        names = [f.name for f in self.frames]
        if len(set(names)) != len(names):
            raise ValueError(f"station {self.index}: frame names are not unique: {names}")


#: The most stations a scan plan may have (0.01 degree steps): more is a typo, not a scan.
MAX_VIEWS = 36_000


@dataclass(frozen=True)
class ScanPlan:
    """Where the turntable stops and at which exposures the frames are taken.

    Attributes
    ----------
    angles_deg : tuple of float
        Turntable angles (reported), in capture order.
    exposures_s : tuple of float
        Exposures of a multi-exposure capture; empty: the camera's own.
    """

    angles_deg: tuple[float, ...]
    exposures_s: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if not self.angles_deg:
            raise ValueError("a scan plan needs at least one turntable angle")
        if any(not (e > 0 and math.isfinite(e)) for e in self.exposures_s):
            raise ValueError(f"exposures must be positive, got {list(self.exposures_s)}")
        if not all(math.isfinite(a) for a in self.angles_deg):
            raise ValueError(f"turntable angles must be finite numbers, got {list(self.angles_deg)[:8]}")
        if len(self.angles_deg) > MAX_VIEWS:
            raise ValueError(f"{len(self.angles_deg)} turntable angles are more than {MAX_VIEWS}")

    @classmethod
    def evenly(cls, views: int, *, start_deg: float = 0.0, exposures_s: Sequence[float] = ()) -> ScanPlan:
        """``views`` angles evenly spaced over one revolution (1 to :data:`MAX_VIEWS`)."""
        if not 1 <= views <= MAX_VIEWS:
            raise ValueError(f"views must be in 1..{MAX_VIEWS}, got {views}")
        return cls(tuple(start_deg + 360.0 * i / views for i in range(views)), tuple(exposures_s))

    def to_dict(self) -> dict:
        return {"angles_deg": list(self.angles_deg), "exposures_s": list(self.exposures_s)}

    @classmethod
    def from_dict(cls, d: Mapping) -> ScanPlan:
        return cls(tuple(float(a) for a in d["angles_deg"]), tuple(float(e) for e in d.get("exposures_s", ())))


@dataclass(frozen=True)
class StationFrames:
    """What a method reads back about one captured station."""

    index: int
    angle_deg: float            # reported by the turntable when the station was captured
    frame_names: tuple[str, ...]


class SessionReader(Protocol):
    """Read access to a captured session (implemented by :class:`scanner.sessions.folder.Session`)."""

    @property
    def projector_size(self) -> tuple[int, int] | None:
        """``(width, height)`` of the projector the session used, or None."""

    def captured_stations(self) -> list[StationFrames]:
        """The complete stations, in index order."""

    def load_frames(self, index: int, names: Sequence[str]) -> np.ndarray:
        """Frames ``names`` of station ``index`` as an (N, H, W[, 3]) array, checksums verified."""


@dataclass(eq=False)
class MethodScan:
    """A range scan produced by a method, with a label naming its file in ``scans/``."""

    label: str
    scan: RangeScan
    timings_s: dict[str, float] = field(default_factory=dict)
    products: Any = None        # method-specific intermediate maps (previews, diagnostics)


@dataclass(frozen=True)
class DeviceNeeds:
    """The devices a method uses besides the camera (``cameras``: names of further cameras)."""

    projector: bool = False
    lasers: int = 0
    turntable: bool = True
    cameras: tuple[str, ...] = ()


class ScanMethod(ABC):
    """A scan method; subclasses set ``name``, ``Options`` and ``capture_options``.

    Construct with :meth:`with_options` (from typed values or strings).
    """

    name: ClassVar[str]
    Options: ClassVar[type]
    capture_options: ClassVar[tuple[str, ...]] = ()
    #: Whether frames are stored in colour (else colour cameras' frames are stored grey).
    colour: ClassVar[bool] = False
    #: Registration options this method's range scans need instead of the defaults (fields of
    #: :class:`scanner.registration.multiview.RegistrationOptions`), e.g. a larger ICP floor for scans
    #: whose surfaces are distorted more than structured light's, on which the defaults were measured.
    registration_overrides: ClassVar[Mapping[str, Any]] = {}
    #: Whether each range scan comes from one station's frames alone, so that stations can be processed
    #: apart and give the same scans: as soon as each is captured (:mod:`scanner.sessions.streaming`) or as
    #: separate tasks of ``scanner batch``. False (the safe default): the method combines stations (a laser
    #: sweep's sectors) and is run over the whole session at once.
    independent_stations: ClassVar[bool] = False

    def __init__(self, options: Any = None) -> None:
        self.options = self.Options() if options is None else options
        if not isinstance(self.options, self.Options):
            raise TypeError(f"{self.name} options must be {self.Options.__name__}, got {type(self.options)}")

    @classmethod
    def with_options(cls, values: Mapping[str, Any] | None = None) -> ScanMethod:
        """The method with option fields replaced (strings are converted to the field's type)."""
        return cls(parse_options(cls.Options, values or {}, what=f"method {cls.name!r}"))

    def options_dict(self, *, capture_only: bool = False) -> dict:
        d = dataclasses.asdict(self.options)
        return {k: v for k, v in d.items() if k in self.capture_options} if capture_only else d

    @abstractmethod
    def needs(self) -> DeviceNeeds:
        """Which devices the method drives."""

    @abstractmethod
    def stations(self, plan: ScanPlan, *, projector_size: tuple[int, int] | None) -> list[Station]:
        """The stations to capture for ``plan``."""

    def pattern_image(self, pattern: str, projector_size: tuple[int, int]) -> np.ndarray:
        """The (height, width) or (height, width, 3) uint8 image of pattern id ``pattern``."""
        raise ScannerError(f"method {self.name!r} has no projector patterns (asked for {pattern!r})")

    def projector_size(self, reader: SessionReader, calibration: RigCalibration) -> tuple[int, int]:
        """The projector size the session's patterns were drawn for (the calibration's if not recorded)."""
        size = reader.projector_size
        if size is None and calibration.projector is not None:
            size = (calibration.projector.width, calibration.projector.height)
        if size is None:
            raise ScannerError(f"the session has no projector size and the calibration no projector; "
                               f"the {self.name} method cannot decode it")
        return tuple(size)

    def scan_count(self, stations: int) -> int | None:
        """How many range scans :meth:`range_scans` yields for ``stations`` captured stations (for
        progress; None if not known in advance). Default: one per station."""
        return stations

    @abstractmethod
    def range_scans(self, reader: SessionReader, calibration: RigCalibration, *,
                    volume: WorkingVolume) -> Iterator[MethodScan]:
        """Range scans from the captured frames, posed from the reported turntable angles."""


def with_white_frame_colour(scan: RangeScan, reader: SessionReader, station: int, white: str, black: str,
                            calibration: RigCalibration) -> RangeScan:
    """``scan`` coloured from station ``station``'s projector-white and black frames (named ``white``,
    ``black``; :mod:`scanner.geometry.surface_colour`)."""
    frames = reader.load_frames(station, [white, black])
    return with_surface_colour(scan, frames[0], frames[1], calibration)


def parse_options(cls: type, values: Mapping[str, Any], *, what: str) -> Any:
    """An instance of dataclass ``cls`` from ``values``; strings are converted to the field types.

    Unknown names or values that do not convert are a :class:`ScannerError`
    naming the valid options.
    """
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ScannerError(f"unknown option(s) {', '.join(unknown)} for {what}; "
                           f"valid options: {', '.join(sorted(fields)) or 'none'}")
    hints = typing.get_type_hints(cls)
    converted = {name: _convert(value, hints[name], name=name, what=what) for name, value in values.items()}
    try:
        return cls(**converted)
    except (TypeError, ValueError) as e:
        raise ScannerError(f"bad option for {what}: {e}") from None


def _convert(value: Any, hint: Any, *, name: str, what: str) -> Any:
    args = typing.get_args(hint)
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        if type(None) in args and (value is None or (isinstance(value, str)
                                                     and value.lower() in ("none", "null"))):
            return None
        hint = next(a for a in args if a is not type(None))
    try:
        if hint is bool:
            if isinstance(value, str):
                if value.lower() in ("1", "true", "yes", "on"):
                    return True
                if value.lower() in ("0", "false", "no", "off"):
                    return False
                raise ValueError(value)
            if isinstance(value, bool) or value in (0, 1):
                return bool(value)
            raise ValueError(value)
        if hint in (int, float, str):
            if hint is int and isinstance(value, float) and not value.is_integer():
                raise ValueError(value)
            if hint is str and not isinstance(value, (str, int, float)):
                raise ValueError(value)
            converted = hint(value)
            if hint is float and not math.isfinite(converted):
                raise ValueError(value)
            return converted
    except (ValueError, TypeError, OverflowError):
        raise ScannerError(f"option {name}={value!r} of {what} is not a valid "
                           f"{getattr(hint, '__name__', hint)}") from None
    return value
