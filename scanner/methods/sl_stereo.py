"""Structured-light-assisted stereo: Gray codes seen by two cameras, matched along rectified rows.

The projector casts the Gray-code sequence of the ``gray`` method (columns and rows, with
inverses); both cameras take every pattern. Depth comes from the calibrated camera pair only
(:mod:`scanner.views.sl_stereo`): the projector needs no calibration at all, only its pattern
size (recorded in the session).
"""

from __future__ import annotations

import functools
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from scanner.decoding.graycode import GrayCodeSequence, GrayDecodeOptions, gray_code_sequence
from scanner.geometry.working_volume import WorkingVolume
from scanner.io.images import to_grey
from scanner.methods.active_stereo import stereo_frames
from scanner.methods.base import (
    DeviceNeeds,
    MethodScan,
    ScanMethod,
    ScanPlan,
    SessionReader,
    Station,
)
from scanner.methods.gray import sequence_image
from scanner.stereo.codes import CodeMatchOptions
from scanner.views.sl_stereo import SLStereoOptions, process_sl_stereo_view


@dataclass(frozen=True)
class SLStereoMethodOptions:
    """Options of the structured-light stereo method.

    Attributes
    ----------
    rows : bool
        Also project the row codes (a capture option): they confirm each match.
    subpixel : bool
        Sub-pixel stripe edges in each camera.
    scale : float
        Match the rectified code maps resized by this factor (the rectification keeps both whole
        views, at about 0.67 of the cameras' resolution on the simulated rig; 1.5 matches at about it).
    max_row_code_diff : float
        Largest row-code difference of a match (projector pixels).
    """

    rows: bool = True
    subpixel: bool = True
    scale: float = 1.5
    max_row_code_diff: float = 1.5

    def view_options(self) -> SLStereoOptions:
        return SLStereoOptions(GrayDecodeOptions(), self.subpixel,
                               CodeMatchOptions(max_row_code_diff=self.max_row_code_diff), self.scale)


@functools.lru_cache(maxsize=8)
def _sequence(width: int, height: int, rows: bool) -> GrayCodeSequence:
    return gray_code_sequence(width, height, rows=rows)


class StructuredLightStereoMethod(ScanMethod):
    """Gray code decoded in two cameras and matched along rectified rows; no projector calibration."""

    name = "sl-stereo"
    Options = SLStereoMethodOptions
    capture_options = ("rows",)

    def needs(self) -> DeviceNeeds:
        return DeviceNeeds(projector=True, cameras=("right",))

    def sequence(self, projector_size: tuple[int, int]) -> GrayCodeSequence:
        return _sequence(int(projector_size[0]), int(projector_size[1]), self.options.rows)

    def stations(self, plan: ScanPlan, *, projector_size: tuple[int, int] | None) -> list[Station]:
        if projector_size is None:
            raise ScannerError("the sl-stereo method needs a projector; add a [projector] section to the rig file")
        frames = tuple(f for spec in self.sequence(projector_size).specs for f in stereo_frames(spec.name, spec.name))
        return [Station(i, float(a), frames) for i, a in enumerate(plan.angles_deg)]

    def pattern_image(self, pattern: str, projector_size: tuple[int, int]) -> np.ndarray:
        return sequence_image(self.sequence(projector_size), pattern, method=self.name)

    def projector_size(self, reader: SessionReader, calibration: RigCalibration) -> tuple[int, int]:
        """The pattern size recorded by the session (never the projector's calibration)."""
        if reader.projector_size is None:
            raise ScannerError("the session does not record its projector's size; the sl-stereo method cannot "
                               "decode it")
        return tuple(reader.projector_size)

    def range_scans(self, reader: SessionReader, calibration: RigCalibration, *,
                    volume: WorkingVolume) -> Iterator[MethodScan]:
        seq = self.sequence(self.projector_size(reader, calibration))
        names = [s.name for s in seq.specs]
        options = self.options.view_options()
        for station in reader.captured_stations():
            left = to_grey(reader.load_frames(station.index, [f"{n}_left" for n in names]))
            right = to_grey(reader.load_frames(station.index, [f"{n}_right" for n in names]))
            products = process_sl_stereo_view(left, right, seq, calibration, station.angle_deg, volume=volume,
                                              options=options)
            yield MethodScan(f"station_{station.index:03d}", products.scan, products.timings_s, products)
