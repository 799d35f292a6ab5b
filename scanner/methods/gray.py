"""The Gray-code structured-light method: one station per view, every pattern at each.

It wraps :func:`scanner.views.gray.process_view` unchanged, so a
session reconstructs exactly as the demo does. With several exposures
(``[scan] exposures_s``) every pattern is taken at each; each exposure is
decoded on its own and, per pixel, the exposure with the highest confidence
is kept (a simple high-dynamic-range merge: dark surfaces from the long
exposure, bright ones from the short).
"""

from __future__ import annotations

import functools
import logging
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from scanner.decoding.graycode import GrayCodeSequence, GrayDecodeOptions, gray_code_sequence
from scanner.geometry.range_scan import RangeScan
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
from scanner.views.gray import ViewOptions, process_view

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class GrayOptions:
    """Options of the Gray-code method.

    Attributes
    ----------
    rows : bool
        Also code the projector rows (a capture option).
    subpixel : bool
        Refine stripe boundaries to sub-pixel precision.
    min_modulation, min_bit_contrast, min_bit_contrast_fraction : float
        The decoder's thresholds (:class:`scanner.decoding.graycode.GrayDecodeOptions`).
    vertex_colour : bool
        Colour the scan from the white and black frames (stored in colour by a colour camera).
    """

    rows: bool = True
    subpixel: bool = True
    vertex_colour: bool = True
    min_modulation: float = GrayDecodeOptions.min_modulation
    min_bit_contrast: float = GrayDecodeOptions.min_bit_contrast
    min_bit_contrast_fraction: float = GrayDecodeOptions.min_bit_contrast_fraction

    def view_options(self) -> ViewOptions:
        return ViewOptions(decode=GrayDecodeOptions(self.min_modulation, self.min_bit_contrast,
                                                    self.min_bit_contrast_fraction),
                           subpixel=self.subpixel)


@functools.lru_cache(maxsize=8)
def _sequence(width: int, height: int, rows: bool) -> GrayCodeSequence:
    return gray_code_sequence(width, height, rows=rows)


def sequence_image(seq: GrayCodeSequence, pattern: str, *, method: str) -> np.ndarray:
    """The image of the pattern named ``pattern`` in ``seq`` (a :class:`ScannerError` if there is none)."""
    for i, spec in enumerate(seq.specs):
        if spec.name == pattern:
            return seq.image(i)
    raise ScannerError(f"the {method} method has no pattern {pattern!r}")


def _frame_name(pattern: str, exposure: int | None) -> str:
    return pattern if exposure is None else f"{pattern}_e{exposure}"


class GrayCodeMethod(ScanMethod):
    """Binary-reflected Gray code with inverse patterns (:mod:`scanner.decoding.graycode`)."""

    name = "gray"
    independent_stations = True
    Options = GrayOptions
    capture_options = ("rows",)

    def needs(self) -> DeviceNeeds:
        return DeviceNeeds(projector=True)

    def sequence(self, projector_size: tuple[int, int]) -> GrayCodeSequence:
        return _sequence(int(projector_size[0]), int(projector_size[1]), self.options.rows)

    def stations(self, plan: ScanPlan, *, projector_size: tuple[int, int] | None) -> list[Station]:
        if projector_size is None:
            raise ScannerError("the gray method needs a projector; add a [projector] section to the rig file")
        patterns = [s.name for s in self.sequence(projector_size).specs]
        exposures = list(enumerate(plan.exposures_s)) if len(plan.exposures_s) > 1 else \
            [(None, plan.exposures_s[0] if plan.exposures_s else None)]
        frames = tuple(FrameSpec(_frame_name(p, k), pattern=p, exposure_s=e, colour=p in ("white", "black"))
                       for k, e in exposures for p in patterns)
        return [Station(i, float(a), frames) for i, a in enumerate(plan.angles_deg)]

    def pattern_image(self, pattern: str, projector_size: tuple[int, int]) -> np.ndarray:
        return sequence_image(self.sequence(projector_size), pattern, method=self.name)

    def range_scans(self, reader: SessionReader, calibration: RigCalibration, *,
                    volume: WorkingVolume) -> Iterator[MethodScan]:
        size = self.projector_size(reader, calibration)
        seq = self.sequence(size)
        view_options = self.options.view_options()
        for station in reader.captured_stations():
            groups = _exposure_groups(station.frame_names, [s.name for s in seq.specs])
            products = []
            for names in groups:
                frames = to_grey(reader.load_frames(station.index, names))
                products.append(process_view(frames, seq, calibration, station.angle_deg, volume=volume,
                                             options=view_options))
            scan = products[0].scan if len(products) == 1 else _merge([p.scan for p in products])
            timings = {k: sum(p.timings_s.get(k, 0.0) for p in products) for k in products[0].timings_s}
            if self.options.vertex_colour:
                t = time.perf_counter()
                scan = with_white_frame_colour(scan, reader, station.index, groups[0][0], groups[0][1],
                                               calibration)
                timings["colour"] = time.perf_counter() - t
            yield MethodScan(f"station_{station.index:03d}", scan, timings, products[0])


def _exposure_groups(names: tuple[str, ...], patterns: list[str]) -> list[list[str]]:
    """The frame names of each exposure, in pattern order."""
    if all(p in names for p in patterns):
        return [patterns]
    groups = []
    k = 0
    while all(_frame_name(p, k) in names for p in patterns):
        groups.append([_frame_name(p, k) for p in patterns])
        k += 1
    if not groups:
        missing = [p for p in patterns if p not in names][:3]
        raise ScannerError(f"the station lacks Gray-code frames (e.g. {', '.join(missing)}); it was captured "
                           f"with other method options: reconstruct with those")
    return groups




def _merge(scans: list[RangeScan]) -> RangeScan:
    """Per pixel, the scan with the highest confidence (the scans share one pose and camera)."""
    conf = np.stack([np.where(s.valid, s.confidence, -1.0) for s in scans])
    best = np.argmax(conf, axis=0)
    pick = lambda arrays: np.take_along_axis(np.stack(arrays), best[None, ..., None] if arrays[0].ndim == 3
                                             else best[None], axis=0)[0]
    first = scans[0]
    return RangeScan(pick([s.points for s in scans]), pick([s.valid for s in scans]),
                     pick([s.confidence for s in scans]), pick([s.normals for s in scans]), first.camera,
                     first.turntable_from_camera.copy(), first.angle_deg)
