"""A calibration session: camera, projector, projector response and turntable axis, frames first.

Through the device interfaces only (nothing here knows whether the rig is simulated), an
*operator* places the board; every frame is written to disk before anything is estimated, in
the layout of :mod:`scanner.rig_calibration.from_frames`, and each step's record is written last, so a
session interrupted anywhere resumes where it stopped. Steps:

1. hand-held poses: for each, the operator holds the board; the whole Gray-code sequence
   (columns and rows, with inverses) is captured; its white frame is the camera's view;
2. the grey-level ramp and an exposure bracket (board held at pose 0) for the responses;
3. the board standing on the platform at several turntable angles (the axis);
4. the board lying flat on the platform (the platform plane).

Then the camera is calibrated from the white frames, the projector from the decoded poses,
the response from the ramp, the axis from the platform views; the result, a
:class:`~calibration.rig_calibration.RigCalibration` with source ``"estimated"`` and quality
figures for every part, is saved atomically as ``rig_calibration.json``.
"""

from __future__ import annotations

import json
import logging
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

from calibration.atomic_io import write_text_atomic
from calibration.boards import parse_board
from calibration.errors import ScannerError
from calibration.intrinsics import IntrinsicsOptions
from calibration.projector_calibration import ProjectorCalibrationOptions
from calibration.rig_calibration import RigCalibration
from drivers.errors import DeviceError
from drivers.rig import Rig
from scanner import __version__
from scanner.decoding.graycode import GrayCodeSequence, PatternSpec, gray_code_sequence
from scanner.io.images import read_8bit, to_grey, write_png
from scanner.progress.events import artifact, task
from scanner.rig_calibration.from_frames import (
    calibrate_camera_from_poses,
    calibrate_projector_from_poses,
    fit_response_from_folder,
    fit_turntable_from_folders,
)
from scanner.rig_calibration.projector_latency import settle_frames
from scanner.rig_calibration.view_capture import capture_view, completed_view, timestamp, view_dir

log = logging.getLogger(__name__)


class BoardOperator(Protocol):
    """Whoever places the calibration board: a person at the terminal, or the simulator."""

    def use_board(self, spec: str) -> None:
        """The board the session uses."""

    def place_board(self, pose_index: int) -> None:
        """Hold the board at hand-held pose ``pose_index`` (each index a different pose)."""

    def place_on_platform(self, *, flat: bool) -> None:
        """Stand the board on the platform facing the camera, or lay it flat, print up."""

    def describe(self) -> str:
        """Who this is, for the log."""


class TerminalOperator:
    """A person at the terminal, prompted for each pose (press Enter when the board is in place)."""

    def __init__(self, *, prompt=input, show=print) -> None:
        self._ask = prompt
        self._show = show

    def _prompt(self, text: str) -> None:
        try:
            self._ask(text)
        except EOFError:
            raise ScannerError("the calibration needs someone at the terminal to place the board, but there is "
                               "no input (run it in an interactive terminal; frames taken so far are kept, "
                               "so the same command resumes)") from None

    def describe(self) -> str:
        return "person at the terminal"

    def use_board(self, spec: str) -> None:
        self._show(f"Calibration board: {spec}")

    def place_board(self, pose_index: int) -> None:
        self._prompt(f"Pose {pose_index + 1}: hold the board still in front of camera and projector, tilted "
                     f"differently from the last pose (15..45 deg), then press Enter ")

    def place_on_platform(self, *, flat: bool) -> None:
        what = "lay the board flat on the platform, print up" if flat else \
            "stand the board on the platform facing the camera (lean it back slightly)"
        self._prompt(f"Now {what}, then press Enter ")


@dataclass(frozen=True)
class CalibrationSessionOptions:
    """What a calibration session captures and how it estimates.

    Attributes
    ----------
    board : str
        Board spec (:func:`calibration.boards.parse_board`).
    hand_poses : int
    turntable_angles_deg : tuple of float
        Reported angles of the standing-board views.
    grey_levels : tuple of int
        Projector levels of the response ramp (0 and 255 included).
    exposure_factors : tuple of float
        Exposure bracket for the camera's response, times the camera's exposure.
    board_thickness_m : float
        Of the board lying flat on the platform.
    camera, projector : options of the estimators.
    """

    board: str = "checkerboard:9x7:0.025"
    hand_poses: int = 14
    turntable_angles_deg: tuple[float, ...] = (-60.0, -40.0, -20.0, 0.0, 20.0, 40.0, 60.0)
    grey_levels: tuple[int, ...] = (0, 16, 32, 48, 64, 96, 128, 160, 192, 224, 255)
    exposure_factors: tuple[float, ...] = (0.125, 0.25, 0.5, 1.0)
    board_thickness_m: float = 0.003
    camera: IntrinsicsOptions = field(default_factory=IntrinsicsOptions)
    projector: ProjectorCalibrationOptions = field(default_factory=ProjectorCalibrationOptions)


def _white_only(width: int, height: int) -> GrayCodeSequence:
    return GrayCodeSequence(width, height, [PatternSpec("white", None, -1, False)])


def _settings(options: CalibrationSessionOptions, projector_size: tuple[int, int] | None) -> dict:
    """What the frames depend on (a folder of other capture settings is refused)."""
    d = asdict(options)
    d.pop("camera")
    d.pop("projector")
    d["projector_size"] = None if projector_size is None else list(projector_size)
    return json.loads(json.dumps(d))


def _estimation(options: CalibrationSessionOptions) -> dict:
    """What only the estimate depends on (other values re-estimate from the frames on disk)."""
    return json.loads(json.dumps({"camera": asdict(options.camera), "projector": asdict(options.projector)}))


def _capture_response(folder: Path, rig: Rig, levels, factors) -> None:
    if (folder / "response.json").exists():
        return
    cam, proj = rig.camera, rig.projector
    w, h = proj.resolution
    level_files, exposure_files, exposures = [], [], []
    settle = settle_frames(rig.calibration)
    for v in levels:
        proj.show(np.full((h, w), int(v), np.uint8))
        for _ in range(settle):                 # frames that may still show the previous level
            cam.capture()
        name = f"level_{int(v):03d}.png"
        write_png(folder / name, to_grey(cam.capture().image))
        level_files.append(name)
    base = cam.exposure_s
    proj.show(np.full((h, w), 255, np.uint8))
    try:
        for f in factors:
            cam.exposure_s = base * float(f)
            name = f"exposure_{round(cam.exposure_s * 1e6):06d}.png"
            write_png(folder / name, to_grey(cam.capture().image))
            exposure_files.append(name)
            exposures.append(cam.exposure_s)
    finally:
        cam.exposure_s = base
        proj.blank()
    write_text_atomic(folder / "response.json", json.dumps(
        {"levels": [int(v) for v in levels], "level_files": level_files, "exposures_s": exposures,
         "exposure_files": exposure_files, "created": timestamp()}, indent=1))




def run_calibration_session(folder: Path, rig: Rig, *, operator: BoardOperator | None = None,
                            options: CalibrationSessionOptions = CalibrationSessionOptions()) -> RigCalibration:
    """Capture (or resume) a calibration session in ``folder`` and estimate the rig's calibration.

    The rig must be open (``with rig:``) and have a camera, projector and turntable. A folder
    holding a finished calibration of the same settings is reused as it is.

    Raises
    ------
    ScannerError
        The folder holds a session of other settings, the rig lacks a device or an operator,
        or an estimator fails (its message says which views to capture again).
    """
    folder = Path(folder)
    operator = operator or rig.operator
    parse_board(options.board)                  # a bad spec fails before anything is written
    if rig.turntable is None:
        raise ScannerError("a calibration session needs a rig with a turntable (calibrate a camera alone with "
                           "'scanner calibrate camera IMAGES...')")
    projector_size = None if rig.projector is None else tuple(rig.projector.resolution)
    settings = _settings(options, projector_size)
    manifest = folder / "session.json"
    result_path = folder / "rig_calibration.json"
    if manifest.exists():
        old = json.loads(manifest.read_text()).get("settings")
        if old != settings:
            raise ScannerError(f"{folder} holds a calibration session of other settings; use another folder "
                               f"or delete this one")
        if result_path.exists() and json.loads(manifest.read_text()).get("estimation") == _estimation(options):
            log.info("reusing the finished calibration in %s", result_path)
            return RigCalibration.load(result_path)
    else:
        folder.mkdir(parents=True, exist_ok=True)
        write_text_atomic(manifest, json.dumps({"software": f"scanner {__version__}", "created": timestamp(),
                                                "settings": settings}, indent=1))
    write_text_atomic(manifest, json.dumps({**json.loads(manifest.read_text()), "estimation": _estimation(options)},
                                           indent=1))
    if not _captured(folder, options, projector=projector_size is not None):
        _capture(folder, rig, operator, options, projector_size)
    calibration = calibrate_folder(folder, options=options, projector_size=projector_size)
    calibration.save(result_path)
    return calibration


def _captured(folder: Path, options: CalibrationSessionOptions, *, projector: bool = True) -> bool:
    return (all(completed_view(folder / "poses", i) for i in range(options.hand_poses))
            and (not projector or (folder / "response" / "response.json").exists())
            and all(completed_view(folder / "turntable", i) for i in range(len(options.turntable_angles_deg)))
            and completed_view(folder / "platform", 0) is not None)


def _show_frame(folder: Path, record, what: str) -> None:
    """Offer a view's first frame (the white one) to a live display."""
    artifact("frame", lambda: read_8bit(view_dir(folder, record.index) / record.frames[0].file), view=what)


def _capture(folder: Path, rig: Rig, operator: BoardOperator | None, options: CalibrationSessionOptions,
             projector_size: tuple[int, int]) -> None:
    """Capture whatever is missing from the session folder."""
    if operator is None:
        raise ScannerError("nobody to place the calibration board: this rig has no operator; run the "
                           "calibration at the terminal (TerminalOperator) or use a known calibration")
    log.info("calibration session in %s, operator: %s", folder, operator.describe())
    operator.use_board(options.board)
    # Without a projector (a laser rig) every view is one frame under the room's light.
    white = _white_only(*(projector_size or (2, 2)))
    gray = white if projector_size is None else gray_code_sequence(*projector_size)
    cam, proj, tt = rig.camera, rig.projector, rig.turntable
    settle = settle_frames(rig.calibration)     # the projector's measured latency, if known
    hand = [i for i in range(options.hand_poses) if completed_view(folder / "poses", i) is None]
    response = proj is not None and not (folder / "response" / "response.json").exists()
    standing = [i for i in range(len(options.turntable_angles_deg))
                if completed_view(folder / "turntable", i) is None]
    platform = completed_view(folder / "platform", 0) is None
    with task("calibration_capture", "calibration session: board views", unit="view",
              total=len(hand) + response + len(standing) + platform) as bar:
        for i in hand:
            bar.update(step=f"hand-held pose {i + 1}/{options.hand_poses}")
            operator.place_board(i)
            record = capture_view(folder / "poses", i, 0.0, camera=cam, projector=proj, turntable=None,
                                  sequence=gray, settle_frames=settle)
            bar.advance()
            _show_frame(folder / "poses", record, f"hand-held pose {i + 1}")
        if response:
            bar.update(step="projector and camera response")
            operator.place_board(0)
            _capture_response(folder / "response", rig, options.grey_levels, options.exposure_factors)
            bar.advance()
        tt.set_motor(True)
        if len(standing) == len(options.turntable_angles_deg):
            tt.home()      # a resumed session keeps the zero of its first run (the platform was returned)
        try:
            if standing:
                operator.place_on_platform(flat=False)
            for i in standing:
                bar.update(step=f"board on the turntable at {options.turntable_angles_deg[i]:g} deg")
                record = capture_view(folder / "turntable", i, options.turntable_angles_deg[i], camera=cam,
                                      projector=proj, turntable=tt, sequence=white, settle_frames=settle)
                bar.advance()
                _show_frame(folder / "turntable", record, f"turntable {options.turntable_angles_deg[i]:g} deg")
            if platform:
                bar.update(step="board flat on the platform")
                tt.rotate_to(0.0)
                operator.place_on_platform(flat=True)
                record = capture_view(folder / "platform", 0, 0.0, camera=cam, projector=proj, turntable=tt,
                                      sequence=white, settle_frames=settle)
                bar.advance()
                _show_frame(folder / "platform", record, "platform")
        finally:
            # Back to zero, so an interrupted session resumes from the same zero (no home sensor).
            try:
                tt.rotate_to(0.0)
            except DeviceError as e:
                log.warning("could not turn the platform back to zero (%s); turn it back by hand before resuming",
                            e)
    if hasattr(operator, "remove_board"):
        operator.remove_board()


def calibrate_folder(folder: Path, *, options: CalibrationSessionOptions,
                     projector_size: tuple[int, int] | None) -> RigCalibration:
    """Estimate every part from a session folder's frames (no devices needed; no projector: camera and axis)."""
    folder = Path(folder)
    board = parse_board(options.board)
    with task("calibration_estimate", "calibration: estimating", total=2 if projector_size is None else 4,
              unit="step", step="camera intrinsics") as bar:
        cam = calibrate_camera_from_poses(folder / "poses", board, options=options.camera)
        log.info("camera: rms %.3f px over %d views", cam.rms_px, len(cam.per_view_rms_px))
        if projector_size is None:
            bar.advance(step="turntable axis")
            axis = fit_turntable_from_folders(folder / "turntable", folder / "platform", board, cam.camera,
                                              board_thickness_m=options.board_thickness_m,
                                              board_points=cam.board_points)
            bar.advance(step="done")
            return RigCalibration(camera=cam.camera, camera_from_base=axis.camera_from_base, source="estimated",
                                  quality={"camera": cam.quality(), "turntable": axis.quality(),
                                           "board": options.board})
        bar.advance(step="projector and camera-projector pose")
        proj = calibrate_projector_from_poses(folder / "poses", board, cam, projector_size,
                                              options=options.projector)
        log.info("projector: rms %.3f px, stereo rms %.3f px", proj.projector_rms_px, proj.stereo_rms_px)
        bar.advance(step="projector response")
        response, camera_gamma = fit_response_from_folder(folder / "response")
        bar.advance(step="turntable axis")
        axis = fit_turntable_from_folders(folder / "turntable", folder / "platform", board, proj.camera,
                                          board_thickness_m=options.board_thickness_m,
                                          board_points=cam.board_points)
        log.info("turntable: residual %.3f mm rms", axis.residual_rms_mm)
        bar.advance(step="done")
    camera_quality = cam.quality()
    camera_quality["refined_with_projector"] = bool(options.projector.refine_intrinsics)
    return RigCalibration(
        camera=proj.camera, projector=proj.projector, camera_from_projector=proj.camera_from_projector,
        camera_from_base=axis.camera_from_base, source="estimated", projector_gamma=response.gamma,
        projector_response=response.response,
        quality={"camera": camera_quality, "projector": proj.quality(),
                 "projector_response": {**response.quality(), "camera_gamma": round(camera_gamma, 5)},
                 "turntable": axis.quality(), "board": options.board})
