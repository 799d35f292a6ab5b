"""The laser-line method: a laser-off and one laser-on frame per laser at every turntable station.

Each station's stripes (:mod:`scanner.decoding.laser_stripe`, on laser-on minus laser-off;
with ``off_frame=False``, as other scanners capture, on the laser-on frame alone, the background
removed by the stripe finder's top-hat) are triangulated on the calibrated laser planes (:mod:`scanner.geometry.laser_triangulation`),
restricted to pixels whose plane point lies in the working volume, moved into
the turntable frame with the station's reported angle, and grouped into
``sectors`` organised range scans (:mod:`scanner.views.laser_sectors`), which the
ordinary registration and fusion take unchanged. Laser scans want many
stations (e.g. ``views = 320``, 1.125 degrees a step, as Ciclop/Horus scan).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from scanner.decoding.laser_stripe import StripeOptions, find_stripe, laser_signal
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
from scanner.progress.events import iterate
from scanner.views.laser_sectors import (
    LaserScanOptions,
    accumulate_sectors,
    allowed_pixels,
    station_points,
)

log = logging.getLogger(__name__)

#: Fewest stations a sector may gather. Below this the stripes of a sector are too far apart to be
#: interpolated into a surface (the simulated vase at 480 px: 24 stops for 16 sectors mesh 35% of it,
#: 48 stops 69%, 90 stops 85%; 8 stops meshed nothing), so such a scan is refused before it is captured.
MIN_STATIONS_PER_SECTOR = 3


def check_station_count(stations: int, sectors: int) -> None:
    """Refuse a laser sweep with too few stations for its sectors, saying what to use instead."""
    need = MIN_STATIONS_PER_SECTOR * sectors
    if stations < need:
        raise ScannerError(f"a laser sweep of {stations} turntable stops is too sparse: each stop gives one "
                           f"stripe per laser, and {sectors} sectors need at least {need} stops "
                           f"({MIN_STATIONS_PER_SECTOR} per sector); scan with --views 180 (the demo's default for the "
                           f"laser; 'views' in a rig file's [scan]) or at least {need}")


@dataclass(frozen=True)
class LaserOptions:
    """Options of the laser method.

    Attributes
    ----------
    lasers : int
        How many lasers (0..lasers-1) are captured (a capture option).
    sectors : int
        Range scans per revolution (:class:`scanner.views.laser_sectors.LaserScanOptions`).
    stripe_method : {"centroid", "gaussian"}
    min_snr : float
    secondary_fraction : float
    max_width_px : float
        Stripe finder settings (:class:`scanner.decoding.laser_stripe.StripeOptions`).
    min_angle_deg : float
        Smallest angle between a camera ray and a laser plane that is triangulated.
    off_frame : bool
        Whether each station has a laser-off frame (a capture option); without it the stripe is
        separated from the background by a top-hat (imported captures of other scanners).
    channel : int or None
        Colour frames: the laser's colour channel (0 red, 1 green, 2 blue, RGB order); None
        averages the channels (grey frames have one anyway).
    overlap : float
        Sectors overlap by this fraction of their width on either side
        (:class:`scanner.views.laser_sectors.LaserScanOptions`).
    max_edge_factor : float
        Interpolation across gaps between stripes: triangles with an edge longer than this
        times the median are dropped (:class:`~scanner.views.laser_sectors.LaserScanOptions`).
    """

    lasers: int = 2
    sectors: int = 16
    stripe_method: str = "centroid"
    min_snr: float = 6.0
    secondary_fraction: float = 0.5
    max_width_px: float = 30.0
    min_angle_deg: float = 5.0
    off_frame: bool = True
    channel: int | None = None
    overlap: float = 0.0
    max_edge_factor: float = 3.0

    def __post_init__(self) -> None:
        if not 1 <= self.lasers <= 8:
            raise ValueError(f"lasers must be in 1..8, got {self.lasers}")
        if self.channel is not None and self.channel not in (0, 1, 2):
            raise ValueError(f"channel must be 0, 1, 2 or none, got {self.channel}")

    def scan_options(self) -> LaserScanOptions:
        return LaserScanOptions(sectors=self.sectors, min_angle_deg=self.min_angle_deg, overlap=self.overlap,
                                max_edge_factor=self.max_edge_factor,
                                stripe=StripeOptions(method=self.stripe_method, min_snr=self.min_snr,
                                                     secondary_fraction=self.secondary_fraction,
                                                     max_width_px=self.max_width_px))


def frame_names(lasers: int, *, off_frame: bool = True) -> list[str]:
    """The frames of a station: ``off`` (unless ``off_frame`` is False) then ``laser0``, ``laser1``, ..."""
    return ["off"] * bool(off_frame) + [f"laser{i}" for i in range(lasers)]


class LaserLineMethod(ScanMethod):
    """Line lasers swept by the turntable (Ciclop/Horus style)."""

    name = "laser"
    Options = LaserOptions
    capture_options = ("lasers", "off_frame")

    def needs(self) -> DeviceNeeds:
        return DeviceNeeds(lasers=self.options.lasers)

    def stations(self, plan: ScanPlan, *, projector_size: tuple[int, int] | None) -> list[Station]:
        check_station_count(len(plan.angles_deg), self.options.sectors)
        n = self.options.lasers
        exposure = plan.exposures_s[0] if plan.exposures_s else None
        off = (FrameSpec("off", exposure_s=exposure),) if self.options.off_frame else ()
        frames = off + tuple(
            FrameSpec(f"laser{i}", lasers=tuple(k == i for k in range(n)), exposure_s=exposure) for i in range(n))
        return [Station(i, float(a), frames) for i, a in enumerate(plan.angles_deg)]

    def scan_count(self, stations: int) -> int | None:
        return min(self.options.sectors, stations)      # one per sector that holds a station

    def range_scans(self, reader: SessionReader, calibration: RigCalibration, *,
                    volume: WorkingVolume) -> Iterator[MethodScan]:
        n = self.options.lasers
        planes = list(calibration.laser_planes)
        if len(planes) < n:
            raise ScannerError(f"the calibration has {len(planes)} laser plane(s) but the scan used {n} laser(s); "
                               f"calibrate them with 'scanner calibrate laser'")
        planes = planes[:n]
        options = self.options.scan_options()
        camera, base = calibration.camera, calibration.camera_from_base
        allowed = [allowed_pixels(camera, p, base, volume, margin_m=options.volume_margin_m) for p in planes]
        stations, t_stripe, t_tri, counts = [], 0.0, 0.0, []
        names = frame_names(n, off_frame=self.options.off_frame)
        first = 1 if self.options.off_frame else 0
        channel = self.options.channel
        for st in iterate(reader.captured_stations(), "laser_stripes", "laser stripes", unit="station"):
            frames = reader.load_frames(st.index, names)
            if frames.shape[1:3] != camera.shape:
                raise ScannerError(f"station {st.index}: frames are {frames.shape[2]}x{frames.shape[1]} but the "
                                   f"calibration's camera is {camera.width}x{camera.height}")
            t0 = time.perf_counter()
            off = frames[0] if self.options.off_frame else None
            stripes = [find_stripe(laser_signal(frames[first + i], off, channel=channel), allowed=allowed[i],
                                   options=options.stripe) for i in range(n)]
            t1 = time.perf_counter()
            stations.append(station_points(camera, planes, stripes, base, st.angle_deg, volume,
                                           min_angle_deg=options.min_angle_deg))
            t_stripe += t1 - t0
            t_tri += time.perf_counter() - t1
            counts.append([s.count for s in stripes])
        if not stations:
            raise ScannerError("the session has no captured stations; capture (or resume) the scan first")
        check_station_count(len(stations), options.sectors)
        log.info("laser stripes: median %s rows per laser and station", np.median(np.array(counts), axis=0))
        per_sector = {"stripes": t_stripe / max(options.sectors, 1), "triangulate": t_tri / max(options.sectors, 1)}
        sectors = accumulate_sectors(camera, stations, base, options=options)
        k = 0
        while True:
            t0 = time.perf_counter()           # the generator builds the sector when asked for it
            scan = next(sectors, None)
            if scan is None:
                break
            yield MethodScan(f"sector_{k:02d}", scan, {**per_sector, "accumulate": time.perf_counter() - t0})
            k += 1
