"""One phase-shift view, from captured frames to a posed, cropped range scan.

The phase counterpart of :func:`scanner.views.gray.process_view`: it
decodes with :func:`scanner.decoding.phase_decode.decode_phase_shift` and triangulates
with the same :func:`scanner.geometry.triangulation.triangulate`, so registration,
fusion and meshing take its range scans unchanged.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from scanner.decoding.phase_decode import PhaseDecodeOptions, PhaseDecoding, decode_phase_shift
from scanner.decoding.phase_shift import PhaseShiftSequence
from scanner.geometry.range_scan import RangeScan
from scanner.geometry.triangulation import TriangulationOptions, triangulate
from scanner.geometry.turntable_pose import turntable_from_camera
from scanner.geometry.working_volume import WorkingVolume


@dataclass(frozen=True)
class PhaseViewOptions:
    """How a phase-shift view is turned into a range scan."""

    decode: PhaseDecodeOptions = field(default_factory=PhaseDecodeOptions)
    triangulation: TriangulationOptions = field(default_factory=TriangulationOptions)


@dataclass(eq=False)
class PhaseViewProducts:
    """The range scan of a view and the intermediate maps (for previews and diagnostics)."""

    scan: RangeScan
    decoding: PhaseDecoding
    projector_x: np.ndarray
    projector_y: np.ndarray
    timings_s: dict[str, float]


def process_phase_view(frames: np.ndarray, sequence: PhaseShiftSequence, calibration: RigCalibration,
                       angle_deg: float, *, volume: WorkingVolume,
                       options: PhaseViewOptions = PhaseViewOptions(),
                       exclude: np.ndarray | None = None) -> PhaseViewProducts:
    """Decode, triangulate, pose (from the reported angle) and crop one phase-shift view.

    Parameters
    ----------
    frames : (N, H, W) array
        The captured frames, in the order of ``sequence``.
    sequence : PhaseShiftSequence
    calibration : RigCalibration
    angle_deg : float
        Turntable angle reported for the view.
    volume : WorkingVolume
    options : PhaseViewOptions
    exclude : (H, W) bool array, optional
        Pixels to drop whatever they decode to (e.g. saturated at every exposure).

    Returns
    -------
    PhaseViewProducts
    """
    if calibration.projector is None:
        raise ScannerError("the rig calibration has no projector; phase shifting needs one")
    if (sequence.width, sequence.height) != (calibration.projector.width, calibration.projector.height):
        raise ScannerError(f"the sequence is for a {sequence.width}x{sequence.height} projector but the calibrated "
                           f"one is {calibration.projector.width}x{calibration.projector.height}; "
                           f"capture with the calibrated projector's resolution")
    if tuple(frames.shape[1:3]) != calibration.camera.shape:
        raise ScannerError(f"frames are {frames.shape[2]}x{frames.shape[1]} but the calibrated camera is "
                           f"{calibration.camera.width}x{calibration.camera.height}; use the calibration "
                           f"of this camera at this resolution")
    t0 = time.perf_counter()
    dec = decode_phase_shift(frames, sequence, options=options.decode)
    if exclude is not None:
        for coord, valid in ((dec.column, dec.column_valid), (dec.row, dec.row_valid)):
            valid &= ~exclude
            coord[exclude] = np.nan
    t1 = time.perf_counter()
    conf = np.where(dec.row_valid, np.minimum(dec.column_confidence, dec.row_confidence), dec.column_confidence)
    scan = triangulate(calibration.camera, calibration.projector, calibration.camera_from_projector,
                       dec.column, dec.row, confidence=conf, options=options.triangulation)
    scan = scan.with_pose(turntable_from_camera(calibration.camera_from_base, angle_deg))
    scan.angle_deg = float(angle_deg)
    scan = volume.crop(scan)
    t2 = time.perf_counter()
    return PhaseViewProducts(scan, dec, dec.column, dec.row, {"decode": t1 - t0, "triangulate": t2 - t1})
