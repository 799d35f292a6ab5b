"""The one-shot colour-stripe method: a single RGB frame per view (:mod:`scanner.decoding.colour.decode`).

Only projector columns are coded, so points are triangulated against the
projector's column planes. Colour cameras are needed (frames are stored in
colour); the object's own colour may vary, since the decoder works on colour
ratios across each stripe edge.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from scanner.decoding.colour.decode import (
    ColourDecodeOptions,
    ColourStripeDecoding,
    ColourStripeSequence,
    colour_stripe_sequence,
    decode_colour_stripes,
)
from scanner.geometry.range_scan import RangeScan
from scanner.geometry.triangulation import TriangulationOptions, triangulate
from scanner.geometry.turntable_pose import turntable_from_camera
from scanner.geometry.working_volume import WorkingVolume
from scanner.methods.base import (
    DeviceNeeds,
    FrameSpec,
    MethodScan,
    ScanMethod,
    ScanPlan,
    SessionReader,
    Station,
)

PATTERN = "colour_stripes"


@dataclass(frozen=True)
class ColourOptions:
    """Options of the colour-stripe method.

    Attributes
    ----------
    stripe_px : int
        Stripe width in projector pixels (a capture option). The default 6 makes stripes about
        8 camera pixels wide on the simulated 1280x1024 rig; stripes under ~4 camera pixels
        decode poorly, so use wider ones with lower camera resolutions (10 at 480 pixels wide).
    camera_gamma : float
        The camera's encoding gamma (value = linear ** camera_gamma, about 1/2.2), undone before
        decoding; 1.0 for linear frames.
    passes : int
        Dynamic-programming passes (more recover more stripes that occlusions put out of order).
    edge_threshold, min_score : float
        Decoder thresholds (:class:`scanner.decoding.colour.decode.ColourDecodeOptions`).
    min_confidence : float
        Decoded pixels whose matches scored less are not triangulated. Their columns are less
        accurate (on the simulated multi-coloured vase at 1280x1024, median error 0.2 projector
        px below a score of 0.3 against 0.06 above 0.6), but leaving them out made the fused
        surface worse there (0.3: median error 0.117 mm against 0.105, completeness 0.88
        against 0.99), hence 0 (keep every decoded pixel) by default.
    """

    stripe_px: int = 6
    camera_gamma: float = ColourDecodeOptions.camera_gamma
    passes: int = ColourDecodeOptions.passes
    edge_threshold: float = ColourDecodeOptions.edge_threshold
    min_score: float = ColourDecodeOptions.min_score
    min_confidence: float = 0.0

    def decode_options(self) -> ColourDecodeOptions:
        return ColourDecodeOptions(edge_threshold=self.edge_threshold, min_score=self.min_score,
                                   passes=self.passes, camera_gamma=self.camera_gamma)


@functools.lru_cache(maxsize=4)
def _sequence(width: int, height: int, stripe_px: int) -> ColourStripeSequence:
    return colour_stripe_sequence(width, height, stripe_px=stripe_px)


@dataclass(eq=False)
class ColourViewProducts:
    scan: RangeScan
    decoding: ColourStripeDecoding
    timings_s: dict[str, float]


def process_colour_view(frame: np.ndarray, sequence: ColourStripeSequence, calibration: RigCalibration,
                        angle_deg: float, *, volume: WorkingVolume,
                        decode: ColourDecodeOptions | None = None,
                        triangulation: TriangulationOptions | None = None,
                        min_confidence: float = 0.0) -> ColourViewProducts:
    """Decode, triangulate (columns only), pose and crop one colour-stripe view (None: default options)."""
    decode = decode or ColourDecodeOptions()
    triangulation = triangulation or TriangulationOptions()
    if calibration.projector is None:
        raise ScannerError("the rig calibration has no projector; colour stripes need one")
    if frame.shape[:2] != calibration.camera.shape:
        raise ScannerError(f"the frame is {frame.shape[1]}x{frame.shape[0]} but the calibrated camera is "
                           f"{calibration.camera.width}x{calibration.camera.height}")
    if frame.ndim != 3:
        raise ScannerError("the colour method needs colour frames, but this one is grey; use a colour "
                           "camera (or another method)")
    t0 = time.perf_counter()
    dec = decode_colour_stripes(frame, sequence, options=decode)
    t1 = time.perf_counter()
    py = np.full(dec.projector_x.shape, np.nan, np.float32)
    px = np.where(dec.confidence >= min_confidence, dec.projector_x, np.nan)
    scan = triangulate(calibration.camera, calibration.projector, calibration.camera_from_projector,
                       px, py, confidence=dec.confidence, options=triangulation)
    scan = scan.with_pose(turntable_from_camera(calibration.camera_from_base, angle_deg))
    scan.angle_deg = float(angle_deg)
    scan = volume.crop(scan)
    return ColourViewProducts(scan, dec, {"decode": t1 - t0, "triangulate": time.perf_counter() - t1})


class ColourStripeMethod(ScanMethod):
    """De Bruijn colour stripes, one frame a view, decoded by multi-pass dynamic programming."""

    name = "colour"
    independent_stations = True
    Options = ColourOptions
    capture_options = ("stripe_px",)
    colour = True

    def needs(self) -> DeviceNeeds:
        return DeviceNeeds(projector=True)

    def sequence(self, projector_size: tuple[int, int]) -> ColourStripeSequence:
        return _sequence(int(projector_size[0]), int(projector_size[1]), int(self.options.stripe_px))

    def stations(self, plan: ScanPlan, *, projector_size: tuple[int, int] | None) -> list[Station]:
        if projector_size is None:
            raise ScannerError("the colour method needs a projector; add a [projector] section to the rig file")
        self.sequence(projector_size)          # validates the stripe width for this projector
        exposure = plan.exposures_s[0] if plan.exposures_s else None
        frames = (FrameSpec(PATTERN, pattern=PATTERN, exposure_s=exposure),)
        return [Station(i, float(a), frames) for i, a in enumerate(plan.angles_deg)]

    def pattern_image(self, pattern: str, projector_size: tuple[int, int]) -> np.ndarray:
        if pattern != PATTERN:
            raise ScannerError(f"the colour method has no pattern {pattern!r}")
        return self.sequence(projector_size).image()

    def range_scans(self, reader: SessionReader, calibration: RigCalibration, *,
                    volume: WorkingVolume) -> Iterator[MethodScan]:
        size = self.projector_size(reader, calibration)
        seq = self.sequence(size)
        for station in reader.captured_stations():
            if PATTERN not in station.frame_names:
                raise ScannerError(f"station {station.index} has no {PATTERN} frame; it was captured with "
                                   f"another method")
            frame = reader.load_frames(station.index, [PATTERN])[0]
            products = process_colour_view(frame, seq, calibration, station.angle_deg, volume=volume,
                                           decode=self.options.decode_options(),
                                           min_confidence=self.options.min_confidence)
            yield MethodScan(f"station_{station.index:03d}", products.scan, products.timings_s, products)
