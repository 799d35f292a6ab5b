"""Active stereo: two cameras and a projector casting a speckle texture, one frame pair per station.

As an OAK-D Pro's dot projector does, the projector only gives bare surfaces a texture to
match; it needs no calibration (the two cameras' stereo calibration gives depth). The
pattern is band-limited binary speckle: white noise low-passed to blobs of ``speckle_px``
projector pixels and thresholded at zero, seeded, so a session's pattern is reproducible.
Each station becomes a range scan through :func:`scanner.views.active_stereo.process_active_stereo_view`.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator
from dataclasses import dataclass

import cv2
import numpy as np

from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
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
)
from scanner.views.active_stereo import ActiveStereoOptions, process_active_stereo_view

PATTERN = "speckle"


@dataclass(frozen=True)
class ActiveStereoMethodOptions:
    """Options of the active-stereo method.

    Attributes
    ----------
    speckle_px : float
        Feature size of the speckle in projector pixels (a capture option).
    seed : int
        Seed of the speckle pattern (a capture option).
    matcher, scale, min_confidence : see :class:`scanner.views.active_stereo.ActiveStereoOptions`.
    """

    speckle_px: float = 3.0
    seed: int = 7
    matcher: str = "sgm"
    scale: float = 0.75
    min_confidence: float = 0.05

    def view_options(self) -> ActiveStereoOptions:
        return ActiveStereoOptions(self.matcher, self.scale, self.min_confidence)


@functools.lru_cache(maxsize=4)
def speckle_pattern(width: int, height: int, feature_px: float, seed: int) -> np.ndarray:
    """(height, width) uint8 binary band-limited speckle (0 or 255, about half lit)."""
    rng = np.random.default_rng(seed)
    noise = cv2.GaussianBlur(rng.normal(size=(height, width)).astype(np.float32), (0, 0), max(feature_px, 0.5) / 2)
    return np.where(noise > 0, 255, 0).astype(np.uint8)


def stereo_frames(pattern: str, name: str) -> tuple[FrameSpec, FrameSpec]:
    """The two frames of one pattern: the main (left) camera's and the right camera's."""
    return FrameSpec(f"{name}_left", pattern=pattern), FrameSpec(f"{name}_right", pattern=pattern, camera="right")


class ActiveStereoMethod(ScanMethod):
    """Speckle-textured two-camera stereo (:mod:`scanner.stereo`)."""

    name = "active-stereo"
    Options = ActiveStereoMethodOptions
    capture_options = ("speckle_px", "seed")
    #: ICP between these scans is biased far more than between structured-light scans, on which the
    #: registration's ICP floor (0.02 deg, 0.01 mm) was measured: speckle-stereo surfaces carry
    #: disparity ripples and fattened depth edges fixed in the camera, not on the object. On the demo's
    #: grey vase the accepted ICP edges corrected turntable poses that were right within 0.05 deg
    #: (median) by 0.11-0.74 deg (median 0.46; 1280 px cameras) and 0.26-0.86 deg (640 px), and with
    #: the structured-light floor registration made the poses worse (0.05 -> 0.34 deg; see the README).
    #: The floor is set to that measured bias (and the translation floor by the same factor, 25), so
    #: ICP can no longer pull the poses by more than it is worth; the turntable prior decides where
    #: the scans cannot.
    registration_overrides = {"icp_floor_deg": 0.5, "icp_floor_m": 2.5e-4}

    def needs(self) -> DeviceNeeds:
        return DeviceNeeds(projector=True, cameras=("right",))

    def stations(self, plan: ScanPlan, *, projector_size: tuple[int, int] | None) -> list[Station]:
        if projector_size is None:
            raise ScannerError("the active-stereo method needs a projector to cast its texture; add a [projector] "
                               "section to the rig file")
        frames = stereo_frames(PATTERN, PATTERN)
        return [Station(i, float(a), frames) for i, a in enumerate(plan.angles_deg)]

    def pattern_image(self, pattern: str, projector_size: tuple[int, int]) -> np.ndarray:
        if pattern != PATTERN:
            raise ScannerError(f"the active-stereo method has no pattern {pattern!r}")
        return speckle_pattern(int(projector_size[0]), int(projector_size[1]), float(self.options.speckle_px),
                               int(self.options.seed))

    def range_scans(self, reader: SessionReader, calibration: RigCalibration, *,
                    volume: WorkingVolume) -> Iterator[MethodScan]:
        options = self.options.view_options()
        for station in reader.captured_stations():
            left, right = to_grey(reader.load_frames(station.index, [f"{PATTERN}_left", f"{PATTERN}_right"]))
            products = process_active_stereo_view(left, right, calibration, station.angle_deg, volume=volume,
                                                  options=options)
            yield MethodScan(f"station_{station.index:03d}", products.scan, products.timings_s, products)
