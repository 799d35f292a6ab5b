"""The phase-shifting structured-light method: one station per view, every pattern at each.

Patterns and decoding are :mod:`scanner.decoding.phase_shift` and
:mod:`scanner.decoding.phase_decode`; each station becomes a range scan through
:func:`scanner.views.phase.process_phase_view`. With several exposures
(``[scan] exposures_s``) the whole sequence is taken at each (frame names end
in ``_e<exposure in microseconds>us``) and merged per pixel by
:func:`scanner.decoding.robust.merge_exposures`: the longest exposure that
does not saturate, so dark surfaces get the long exposure and highlights the
short one; pixels saturated at every exposure are dropped.

The projector response is pre-distorted into the patterns from the
``projector_gamma`` option (patterns are drawn before any calibration is at
hand; :func:`scanner.sessions.start.start_scan` sets it from the rig's
calibrated ``RigCalibration.projector_gamma`` when the rig file does not). A calibration whose
gamma differs is reported when reconstructing.
"""

from __future__ import annotations

import functools
import logging
import math
import re
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from scanner.decoding.phase_decode import PhaseDecodeOptions
from scanner.decoding.phase_shift import PhaseShiftSequence, phase_shift_sequence
from scanner.decoding.robust import merge_exposures
from scanner.geometry.working_volume import WorkingVolume
from scanner.io.images import to_grey
from scanner.methods.base import (
    DeviceNeeds,
    FrameSpec,
    MethodScan,
    ScanMethod,
    ScanPlan,
    SessionReader,
    Station,
    with_white_frame_colour,
)
from scanner.views.phase import PhaseViewOptions, process_phase_view

log = logging.getLogger(__name__)
_EXPOSURE = re.compile(r"_e(\d+)us$")


@dataclass(frozen=True)
class PhaseOptions:
    """Options of the phase-shifting method.

    Attributes
    ----------
    unwrapping : {"gray", "temporal"}
        Complementary Gray code or multi-frequency (a capture option).
    steps, period_px, rows, coarse_steps, ratio, projector_gamma
        The sequence (capture options; see :func:`scanner.decoding.phase_shift.phase_shift_sequence`).
    min_modulation, min_modulation_fraction, saturation_level, camera_gamma, min_neighbour_modulation_fraction
        The decoder's settings (:class:`scanner.decoding.phase_decode.PhaseDecodeOptions`). The
        mixed-pixel filter is on (0.5) here: it removes most wrong decodes on shadow and
        depth edges for a few per cent of the pixels (fewer at higher resolution).
    vertex_colour : bool
        Colour the scan from the white and black frames (stored in colour by a colour camera).
    """

    unwrapping: str = "gray"
    steps: int = 8
    period_px: float = 8.0
    rows: bool = True
    coarse_steps: int = 4
    ratio: float = 12.0
    projector_gamma: float | None = None
    min_modulation: float = PhaseDecodeOptions.min_modulation
    min_modulation_fraction: float = PhaseDecodeOptions.min_modulation_fraction
    saturation_level: float | None = PhaseDecodeOptions.saturation_level
    camera_gamma: float | None = None
    min_neighbour_modulation_fraction: float | None = 0.5
    vertex_colour: bool = True

    def __post_init__(self) -> None:
        # Fail on a bad sequence when the options are given, not at the first capture.
        _sequence(64, 48, self)

    def view_options(self) -> PhaseViewOptions:
        return PhaseViewOptions(decode=PhaseDecodeOptions(
            min_modulation=self.min_modulation, min_modulation_fraction=self.min_modulation_fraction,
            saturation_level=self.saturation_level, camera_gamma=self.camera_gamma,
            min_neighbour_modulation_fraction=self.min_neighbour_modulation_fraction))


@functools.lru_cache(maxsize=8)
def _sequence(width: int, height: int, o: PhaseOptions) -> PhaseShiftSequence:
    return phase_shift_sequence(width, height, steps=o.steps, period_px=o.period_px, unwrapping=o.unwrapping,
                                rows=o.rows, coarse_steps=o.coarse_steps, ratio=o.ratio,
                                projector_gamma=o.projector_gamma)


def _frame_name(pattern: str, exposure_s: float | None) -> str:
    return pattern if exposure_s is None else f"{pattern}_e{round(exposure_s * 1e6)}us"


class PhaseShiftMethod(ScanMethod):
    """N-step phase shifting with Gray-code or multi-frequency unwrapping."""

    name = "phase"
    independent_stations = True
    Options = PhaseOptions
    capture_options = ("unwrapping", "steps", "period_px", "rows", "coarse_steps", "ratio", "projector_gamma")

    def needs(self) -> DeviceNeeds:
        return DeviceNeeds(projector=True)

    def sequence(self, projector_size: tuple[int, int]) -> PhaseShiftSequence:
        return _sequence(int(projector_size[0]), int(projector_size[1]), self.options)

    def stations(self, plan: ScanPlan, *, projector_size: tuple[int, int] | None) -> list[Station]:
        if projector_size is None:
            raise ScannerError("the phase method needs a projector; add a [projector] section to the rig file")
        patterns = [s.name for s in self.sequence(projector_size).specs]
        exposures = list(plan.exposures_s) if len(plan.exposures_s) > 1 else [None]
        single = plan.exposures_s[0] if len(plan.exposures_s) == 1 else None
        frames = tuple(FrameSpec(_frame_name(p, e), pattern=p, exposure_s=e if e is not None else single,
                                 colour=p in ("white", "black"))
                       for e in exposures for p in patterns)
        return [Station(i, float(a), frames) for i, a in enumerate(plan.angles_deg)]

    def pattern_image(self, pattern: str, projector_size: tuple[int, int]) -> np.ndarray:
        seq = self.sequence(projector_size)
        try:
            return seq.image(seq.index(pattern))
        except KeyError:
            raise ScannerError(f"the phase method has no pattern {pattern!r}") from None

    def range_scans(self, reader: SessionReader, calibration: RigCalibration, *,
                    volume: WorkingVolume) -> Iterator[MethodScan]:
        size = self.projector_size(reader, calibration)
        if calibration.projector_gamma is not None and not math.isclose(
                self.options.projector_gamma or 1.0, calibration.projector_gamma, rel_tol=0.02):
            log.warning("the calibration's projector gamma is %.3f but the patterns were pre-distorted for %s; "
                        "capture with --method-option projector_gamma=%.3f for the most accurate phase",
                        calibration.projector_gamma, self.options.projector_gamma, calibration.projector_gamma)
        seq = self.sequence(size)
        patterns = [s.name for s in seq.specs]
        view_options = self.options.view_options()
        for station in reader.captured_stations():
            groups = _exposure_groups(station.frame_names, patterns)
            exclude = None
            if len(groups) == 1:
                frames = to_grey(reader.load_frames(station.index, groups[0][1]))
            else:
                merged = merge_exposures([to_grey(reader.load_frames(station.index, names)) for _, names in groups],
                                         [e for e, _ in groups], camera_gamma=self.options.camera_gamma)
                frames, exclude = merged.frames, merged.saturated
            products = process_phase_view(frames, seq, calibration, station.angle_deg, volume=volume,
                                          options=view_options, exclude=exclude)
            scan, timings = products.scan, dict(products.timings_s)
            if self.options.vertex_colour:
                t = time.perf_counter()
                names = groups[0][1]            # white and black come first in every exposure's frames
                scan = with_white_frame_colour(scan, reader, station.index, names[0], names[1], calibration)
                timings["colour"] = time.perf_counter() - t
            yield MethodScan(f"station_{station.index:03d}", scan, timings, products)


def _exposure_groups(names: tuple[str, ...], patterns: list[str]) -> list[tuple[float | None, list[str]]]:
    """(exposure, frame names in pattern order) of each exposure the station was captured at."""
    if all(p in names for p in patterns):
        return [(None, patterns)]
    exposures = sorted({int(m.group(1)) for n in names if (m := _EXPOSURE.search(n))})
    groups = [(us * 1e-6, [f"{p}_e{us}us" for p in patterns]) for us in exposures]
    groups = [(e, g) for e, g in groups if all(n in names for n in g)]
    if not groups:
        missing = [p for p in patterns if p not in names][:3]
        raise ScannerError(f"the station lacks phase-shift frames (e.g. {', '.join(missing)}); it was captured "
                           f"with other method options: reconstruct with those")
    return groups


