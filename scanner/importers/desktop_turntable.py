"""The desktop-turntable layout: a webcam, one line laser and a stepper turntable (github srv/desktop_3d_scanner).

::

    FOLDER/scan_frames/step_num1.jpg .. step_numN.jpg
                                  one revolution, one frame a step, the laser on (there are no
                                  laser-off frames: the stripe finder's top-hat removes the background)
    FOLDER/camera_calib_images/   the checkerboard, hand-held (camera intrinsics)
    FOLDER/laser_calib_images/    the checkerboard crossed by the laser line (the laser plane)
    FOLDER/table_frames/step_num_tableK.jpg
                                  the platform and its ArUco markers at step K (the scan's numbering:
                                  the turntable axis, and the markers' scale from the laser line)
    FOLDER/table_frames/TableCalib.jpg
                                  the platform before the scan (its plane; optional)
    FOLDER/stored_calib/          that project's own results: not used (this project calibrates from
                                  the images), only compared with in ``import.json``

Station ``k`` (from 0) is at ``k * step_deg`` (default ``360 / N``: one revolution), in the sense
the markers show (the reported angles grow counter-clockwise seen from above, the convention of
:mod:`calibration.frames`). Options (``scanner import --option NAME=VALUE``) are the fields of
:class:`Options`.
"""

from __future__ import annotations

import logging
import re
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from scanner.importers.base import (
    ImportedStation,
    ImportPlan,
    SourceFrame,
    check_files,
    decoded_shape,
    file_digest,
)
from scanner.rig_calibration.laser_turntable import (
    MARKER_SCALES,
    PhotoCalibrationOptions,
    calibrate_laser_turntable,
    check_on_frames,
)

log = logging.getLogger(__name__)

NAME = "desktop-turntable"
SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff")
CHANNELS = {"red": 0, "green": 1, "blue": 2, "grey": None}
DIRECTIONS = ("auto", "ccw", "cw")


@dataclass(frozen=True)
class Options:
    """Options of the desktop-turntable importer.

    Attributes
    ----------
    board : str
        The checkerboard of ``camera_calib_images`` and ``laser_calib_images``.
    step_deg : float or None
        Turntable step between frames; None: one revolution over the frames (360 / N).
    direction : {"auto", "ccw", "cw"}
        Sense of the steps seen from above; auto: from the markers.
    laser_colour : {"red", "green", "blue", "grey"}
    marker_dictionary : str
    marker_size_mm : float
        The markers' nominal printed side.
    marker_scale : {"laser", "nominal"}
        See :mod:`scanner.rig_calibration.laser_turntable`.
    working_radius_mm, working_height_mm : float
        The working volume (a cylinder on the platform about the axis): points outside are dropped.
    sectors, overlap, max_edge_factor
        The laser method's options (:class:`scanner.methods.laser.LaserOptions`). With one laser
        each sector is a strip of the surface as wide as its turn: overlapping sectors (each
        station in three) give the fusion every part twice, and a face swept fast (nearly
        parallel to the laser sheet) leaves stripes up to a few mm apart, which are bridged up to
        six times the median spacing instead of three.
    board_views, laser_views : int or None
        Use at most this many of the camera / laser calibration images (evenly spaced); None: all.
    """

    board: str = "checkerboard:8x6:0.04"
    step_deg: float | None = None
    direction: str = "auto"
    laser_colour: str = "green"
    marker_dictionary: str = "DICT_4X4_50"
    marker_size_mm: float = 30.0
    marker_scale: str = "laser"
    working_radius_mm: float = 100.0
    working_height_mm: float = 200.0
    sectors: int = 16
    overlap: float = 1.0
    max_edge_factor: float = 6.0
    board_views: int | None = None
    laser_views: int | None = None

    def __post_init__(self) -> None:
        if self.direction not in DIRECTIONS:
            raise ValueError(f"direction must be one of {DIRECTIONS}, got {self.direction!r}")
        if self.laser_colour not in CHANNELS:
            raise ValueError(f"laser_colour must be one of {tuple(CHANNELS)}, got {self.laser_colour!r}")
        if self.marker_scale not in MARKER_SCALES:
            raise ValueError(f"marker_scale must be one of {MARKER_SCALES}, got {self.marker_scale!r}")
        for name in ("marker_size_mm", "working_radius_mm", "working_height_mm"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.step_deg is not None and not 0 < abs(self.step_deg) <= 360:
            raise ValueError(f"step_deg must be in (0, 360], got {self.step_deg}")


@dataclass(frozen=True, eq=False)
class Source:
    """The files of a desktop-turntable folder, checked."""

    folder: Path
    scan_frames: list[Path]                 # in step order (step 1 first)
    board_images: list[Path]
    laser_images: list[Path]
    table_views: list[tuple[int, Path]]     # (step number, file)
    table_start: Path | None
    camera_size: tuple[int, int]            # (width, height) of the first scan frame


def _numbered(folder: Path, prefix: str) -> dict[int, Path]:
    pattern = re.compile(rf"{re.escape(prefix)}(\d+)$")
    out = {}
    for p in folder.iterdir() if folder.is_dir() else ():
        m = pattern.match(p.stem)
        if m and p.suffix.lower() in SUFFIXES and p.is_file():
            out[int(m.group(1))] = p
    return out


def _images(folder: Path) -> list[Path]:
    return sorted((p for p in folder.iterdir() if p.suffix.lower() in SUFFIXES and p.is_file()),
                  key=lambda p: (len(p.stem), p.stem)) if folder.is_dir() else []


def _evenly(paths: list[Path], at_most: int | None) -> list[Path]:
    if at_most is None or len(paths) <= at_most:
        return paths
    return [paths[i] for i in np.linspace(0, len(paths) - 1, at_most).round().astype(int)]


def detect(folder: Path) -> bool:
    """Whether ``folder`` looks like this layout (it has ``scan_frames/step_numK`` images)."""
    return bool(_numbered(Path(folder) / "scan_frames", "step_num"))


def read_source(folder: Path, options: Options) -> Source:
    """Find and check the source's files; every problem is one :class:`ScannerError` naming the file or folder."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ScannerError(f"{folder} is not a folder; give the folder of the desktop-turntable capture")
    frames = _numbered(folder / "scan_frames", "step_num")
    if not frames:
        raise ScannerError(f"{folder / 'scan_frames'} holds no step_numK images; is {folder} a desktop-turntable "
                           f"capture (see 'scanner import --help')?")
    steps = sorted(frames)
    gaps = sorted(set(range(1, steps[-1] + 1)) - set(steps))
    if steps[0] != 1 or gaps:
        raise ScannerError(f"{folder / 'scan_frames'}: frames step_num{gaps[0] if gaps else 1} is missing "
                           f"(steps must run 1..{steps[-1]} without gaps)")
    board = _evenly(_images(folder / "camera_calib_images"), options.board_views)
    laser = _evenly(_images(folder / "laser_calib_images"), options.laser_views)
    for what, paths in (("camera_calib_images", board), ("laser_calib_images", laser)):
        if len(paths) < 3:
            raise ScannerError(f"{folder / what} holds {len(paths)} image(s); the camera and the laser plane need "
                               f"views of the checkerboard there (3 or more)")
    table = _numbered(folder / "table_frames", "step_num_table")
    outside = sorted(k for k in table if k > steps[-1])
    if outside:
        raise ScannerError(f"{folder / 'table_frames'}: step_num_table{outside[0]} is beyond the scan's "
                           f"{steps[-1]} steps")
    if len(table) < 3:
        raise ScannerError(f"{folder / 'table_frames'} holds {len(table)} step_num_tableK image(s); the turntable "
                           f"axis needs the platform's markers at 3 or more steps")
    start = folder / "table_frames" / "TableCalib.jpg"
    check_files([frames[k] for k in steps], "scan frames")
    # Every frame decodes, at one size, before anything is written.
    sizes = {}
    for k in steps:
        data, _ = file_digest(frames[k])
        sizes.setdefault(decoded_shape(data, frames[k])[1][:2], []).append(frames[k].name)
    if len(sizes) > 1:
        common = max(sizes, key=lambda s: len(sizes[s]))
        odd = next(names[0] for s, names in sizes.items() if s != common)
        raise ScannerError(f"{folder / 'scan_frames'}: {odd} is not {common[1]}x{common[0]} like the other frames; "
                           f"every frame of a scan must have one size")
    shape = next(iter(sizes))
    return Source(folder.resolve(), [frames[k].resolve() for k in steps], [p.resolve() for p in board],
                  [p.resolve() for p in laser], [(k, table[k].resolve()) for k in sorted(table)],
                  start.resolve() if start.is_file() else None, (shape[1], shape[0]))


def step_deg(source: Source, options: Options) -> float:
    return float(options.step_deg) if options.step_deg is not None else 360.0 / len(source.scan_frames)


def calibrate(source: Source, options: Options) -> RigCalibration:
    """Camera, laser plane and turntable axis from the source's calibration images (this project's estimators)."""
    step = step_deg(source, options)
    photo = PhotoCalibrationOptions(board=options.board, laser_channel=CHANNELS[options.laser_colour],
                                    marker_dictionary=options.marker_dictionary,
                                    marker_size_m=options.marker_size_mm / 1000.0, marker_scale=options.marker_scale)
    views = [(p.stem, (k - 1) * step, p) for k, p in source.table_views]
    calibration, markers = calibrate_laser_turntable(source.board_images, [source.laser_images], views,
                                                     platform_image=source.table_start, options=photo)
    if options.direction != "auto" and markers.sense != (-1.0 if options.direction == "cw" else 1.0):
        raise ScannerError(f"direction={options.direction}, but the platform's markers turn the other way "
                           f"({markers.extra['sense']} seen from above); use direction=auto")
    calibration.quality["turntable"]["step_deg"] = step
    # The axis and the nominal steps checked on the scan's own frames (not used above): the markers
    # the object leaves visible, half a turn apart.
    frames_ = [(markers.sense * k * step, p) for k, p in enumerate(source.scan_frames)]
    calibration.quality["turntable"]["check_on_scan_frames"] = check_on_frames(
        frames_, markers, calibration, dictionary=options.marker_dictionary)
    calibration.source = f"estimated from the calibration images of {source.folder}"
    return calibration


def sense_of(calibration: RigCalibration, options: Options) -> float:
    """+1 if the source's steps turn counter-clockwise seen from above."""
    if options.direction != "auto":
        return -1.0 if options.direction == "cw" else 1.0
    found = calibration.quality.get("turntable", {}).get("sense")
    if found is None:
        raise ScannerError("the calibration does not say which way the turntable turns; pass direction=ccw or cw")
    return -1.0 if found == "clockwise" else 1.0


def plan(source: Source, options: Options) -> ImportPlan:
    """The session to write (without its calibration, which :func:`calibrate` or a resumed session gives)."""
    step = step_deg(source, options)
    n = len(source.scan_frames)
    channel = CHANNELS[options.laser_colour]
    stations = [ImportedStation(k * step, (SourceFrame("laser0", p),)) for k, p in enumerate(source.scan_frames)]
    comment = (f"{n} frames of a webcam, one {options.laser_colour} line laser and a stepper turntable "
               f"({step:g} deg a step); github srv/desktop_3d_scanner layout")
    return ImportPlan(source.folder, NAME, "laser",
                      {"lasers": 1, "off_frame": False, "channel": channel, "sectors": options.sectors,
                       "overlap": options.overlap, "max_edge_factor": options.max_edge_factor},
                      stations, source.camera_size, options.working_radius_mm / 1000.0, options.working_height_mm / 1000.0,
                      rig_comment=comment, report={"options": asdict(options)})


def with_sense(plan_: ImportPlan, sense: float) -> ImportPlan:
    """The plan with its stations' angles in the turntable's true sense (counter-clockwise positive)."""
    plan_.stations = [ImportedStation(sense * s.angle_deg + 0.0, s.frames) for s in plan_.stations]
    return plan_


def stored_comparison(source: Source, calibration: RigCalibration) -> dict:
    """How the estimated camera compares with that project's own ``stored_calib`` of the same size (if any)."""
    from calibration.opencv_storage import read_opencv

    out = {}
    cam = calibration.camera
    for path in sorted((source.folder / "stored_calib").glob("*.yaml")):
        try:
            ref = read_opencv(path, image_size=(cam.width, cam.height)).camera
        except ScannerError:
            continue
        if abs(ref.K[0, 2] - cam.K[0, 2]) > 0.2 * cam.width:       # a calibration of another resolution
            continue
        out[path.name] = {k: round(float((cam.K[i, j] - ref.K[i, j]) / ref.K[i, j] * 100), 3)
                          for k, (i, j) in (("fx_pct", (0, 0)), ("fy_pct", (1, 1)), ("cx_pct", (0, 2)),
                                            ("cy_pct", (1, 2)))}
    return out
