"""The calibration of a scanning rig, and its JSON file.

The file is human-readable JSON with a format version and units, so other tools
can read it. Frames are those of :mod:`calibration.frames`. Every part but the
camera is optional: a laser turntable has no projector, a stereo rig has a
second camera, and so on. Estimators (``calibration.*``) fill in the parts
they calibrate and record how good each one is under ``quality`` (a JSON
object per part, e.g. ``quality["camera"] = {"rms_px": ..., "per_view_rms_px":
{...}, "std": {...}}``).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calibration.atomic_io import write_text_atomic
from calibration.camera_model import CameraModel
from calibration.errors import ScannerError

FORMAT_VERSION = 1


@dataclass(frozen=True, eq=False)
class LaserPlane:
    """A laser sheet in the camera frame: points ``x`` with ``normal . x = distance_m``.

    ``normal`` is a unit vector (3,) pointing away from the camera side
    convention the estimator documents; ``residual_mm`` is the RMS distance of
    the calibration points from the plane, if known.
    """

    normal: np.ndarray
    distance_m: float
    residual_mm: float | None = None

    def to_dict(self) -> dict:
        return {"normal": np.asarray(self.normal, float).tolist(), "distance_m": float(self.distance_m),
                "residual_mm": self.residual_mm}

    @classmethod
    def from_dict(cls, d: dict) -> LaserPlane:
        n = np.asarray(d["normal"], dtype=float).reshape(3)
        return cls(n, float(d["distance_m"]), d.get("residual_mm"))


@dataclass(eq=False)
class StereoPair:
    """A second camera (``right``) and its pose: ``right_from_camera`` maps camera-frame points into it.

    ``R``/``T`` of OpenCV's ``stereoCalibrate`` are the rotation and translation
    of ``right_from_camera``; ``E`` and ``F`` are the essential and fundamental
    matrices (pixels of ``camera`` to pixels of ``right``).
    """

    right: CameraModel
    right_from_camera: np.ndarray
    E: np.ndarray | None = None
    F: np.ndarray | None = None

    def to_dict(self) -> dict:
        return {"right": self.right.to_dict(), "right_from_camera": np.asarray(self.right_from_camera).tolist(),
                "E": None if self.E is None else np.asarray(self.E).tolist(),
                "F": None if self.F is None else np.asarray(self.F).tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> StereoPair:
        return cls(CameraModel.from_dict(d["right"]), np.array(d["right_from_camera"], dtype=float),
                   None if d.get("E") is None else np.array(d["E"], dtype=float),
                   None if d.get("F") is None else np.array(d["F"], dtype=float))


@dataclass(eq=False)
class RigCalibration:
    """Everything reconstruction needs to know about the rig's geometry.

    Attributes
    ----------
    camera, projector : CameraModel
    camera_from_projector : (4, 4) array
        Projector frame to camera frame.
    camera_from_base : (4, 4) array
        The turntable frame at a reported angle of zero (the base frame) to the
        camera frame. Its z column is the turntable axis seen from the camera,
        its translation the axis point on the platform surface.
    source : str
        Where the numbers come from (``"factory"``, ``"estimated"``, ...).
    projector_gamma : float or None
        The projector's response: linear light = (pixel value / 255) ** gamma.
    projector_response : (256,) array or None
        Measured linear light (0..1) for each projector pixel value, when a
        curve was measured rather than only a gamma fitted.
    projector_latency_frames : int or None
        Camera frames between showing a pattern and seeing it (measured); the
        capture discards this many frames after each pattern change.
    laser_planes : list of LaserPlane
        One per line laser, in laser index order (camera frame).
    stereo : StereoPair or None
    quality : dict
        Per part (``"camera"``, ``"projector"``, ``"turntable"``, ``"laser"``,
        ``"stereo"``), the estimator's quality figures, JSON-ready.
    """

    camera: CameraModel
    projector: CameraModel | None = None
    camera_from_projector: np.ndarray = field(default_factory=lambda: np.eye(4))
    camera_from_base: np.ndarray = field(default_factory=lambda: np.eye(4))
    source: str = "unknown"
    projector_gamma: float | None = None
    projector_response: np.ndarray | None = None
    projector_latency_frames: int | None = None
    laser_planes: list[LaserPlane] = field(default_factory=list)
    stereo: StereoPair | None = None
    quality: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "format": "scanner-rig-calibration",
            "version": FORMAT_VERSION,
            "units": {"length": "m", "angle": "deg", "pixel": "px"},
            "source": self.source,
            "camera": self.camera.to_dict(),
            "projector": None if self.projector is None else self.projector.to_dict(),
            "camera_from_projector": np.asarray(self.camera_from_projector).tolist(),
            "camera_from_base": np.asarray(self.camera_from_base).tolist(),
            "projector_gamma": self.projector_gamma,
            "projector_response": None if self.projector_response is None
            else np.asarray(self.projector_response, float).tolist(),
            "projector_latency_frames": self.projector_latency_frames,
            "laser_planes": [p.to_dict() for p in self.laser_planes],
            "stereo": None if self.stereo is None else self.stereo.to_dict(),
            "quality": self.quality,
        }

    @classmethod
    def from_dict(cls, d: dict) -> RigCalibration:
        if d.get("format") != "scanner-rig-calibration":
            raise ScannerError("not a rig calibration file (missing format 'scanner-rig-calibration')")
        if int(d.get("version", 0)) > FORMAT_VERSION:
            raise ScannerError(f"rig calibration version {d['version']} is newer than this program "
                               f"understands ({FORMAT_VERSION}); upgrade scanner")
        return cls(
            camera=CameraModel.from_dict(d["camera"]),
            projector=None if d.get("projector") is None else CameraModel.from_dict(d["projector"]),
            camera_from_projector=np.array(d["camera_from_projector"], dtype=float),
            camera_from_base=np.array(d["camera_from_base"], dtype=float),
            source=d.get("source", "unknown"),
            projector_gamma=d.get("projector_gamma"),
            projector_response=None if d.get("projector_response") is None
            else np.array(d["projector_response"], dtype=float),
            projector_latency_frames=d.get("projector_latency_frames"),
            laser_planes=[LaserPlane.from_dict(p) for p in d.get("laser_planes", [])],
            stereo=None if d.get("stereo") is None else StereoPair.from_dict(d["stereo"]),
            quality=dict(d.get("quality", {})),
        )

    def save(self, path: str | os.PathLike) -> None:
        """Write the calibration as JSON, atomically."""
        write_text_atomic(Path(path), json.dumps(self.to_dict(), indent=2))

    @classmethod
    def load(cls, path: str | os.PathLike) -> RigCalibration:
        try:
            d = json.loads(Path(path).read_text())
        except FileNotFoundError:
            raise ScannerError(f"calibration file {path} does not exist") from None
        except (OSError, ValueError) as e:
            raise ScannerError(f"cannot read calibration file {path}: {e}") from None
        try:
            return cls.from_dict(d)
        except (KeyError, TypeError, ValueError, IndexError) as e:
            raise ScannerError(f"calibration file {path} is incomplete or malformed ({type(e).__name__}: {e}); "
                               f"write it again with 'scanner calibrate ...' or import it with "
                               f"'scanner calibration import'") from None

