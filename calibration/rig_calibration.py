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


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.floating)) and not isinstance(value, bool) and bool(np.isfinite(value))


def _check_rigid(what: str, pose) -> None:
    pose = np.asarray(pose, dtype=float)
    if pose.shape != (4, 4) or not np.isfinite(pose).all() or np.abs(pose).max() > 1e4:
        raise ValueError(f"{what} must be a finite 4x4 matrix (metres)")
    r = pose[:3, :3]
    if not (np.allclose(r @ r.T, np.eye(3), atol=1e-4) and np.linalg.det(r) > 0
            and np.allclose(pose[3], [0, 0, 0, 1])):
        raise ValueError(f"{what} is not a rigid transform (rotation and translation)")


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

    def check(self) -> None:
        """Raise ValueError naming the part whose numbers cannot be used (not finite, not rigid, ...)."""
        parts = [("camera", self.camera), ("projector", self.projector)]
        parts += [("stereo right camera", self.stereo.right)] if self.stereo is not None else []
        for what, model in parts:
            if model is not None:
                try:
                    model.check()
                except ValueError as e:
                    raise ValueError(f"{what}: {e}") from None
        poses = [("camera_from_projector", self.camera_from_projector), ("camera_from_base", self.camera_from_base)]
        poses += [("stereo right_from_camera", self.stereo.right_from_camera)] if self.stereo is not None else []
        for what, pose in poses:
            _check_rigid(what, pose)
        if self.stereo is not None:
            for what, m in (("stereo E", self.stereo.E), ("stereo F", self.stereo.F)):
                if m is not None and (np.shape(m) != (3, 3) or not np.isfinite(m).all()):
                    raise ValueError(f"{what} must be a finite 3x3 matrix")
        for i, plane in enumerate(self.laser_planes):
            if not (np.isfinite(plane.normal).all() and abs(np.linalg.norm(plane.normal) - 1) < 1e-3
                    and _is_number(plane.distance_m)):
                raise ValueError(f"laser plane {i} must have a finite unit normal and distance_m")
        if self.projector_gamma is not None and not (_is_number(self.projector_gamma) and self.projector_gamma > 0):
            raise ValueError(f"projector_gamma {self.projector_gamma!r} is not a number > 0")
        if self.projector_response is not None and (np.ndim(self.projector_response) != 1
                                                    or not np.isfinite(self.projector_response).all()):
            raise ValueError("projector_response must be a list of finite numbers")
        latency = self.projector_latency_frames
        if latency is not None and (isinstance(latency, bool) or not isinstance(latency, int) or latency < 0):
            raise ValueError(f"projector_latency_frames {latency!r} is not a whole number >= 0")
        if not isinstance(self.quality, dict) or not isinstance(self.source, str):
            raise ValueError("quality must be an object and source a string")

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
            if not isinstance(d, dict):
                raise TypeError(f"it holds a JSON {type(d).__name__}, not an object")
            rig = cls.from_dict(d)
            rig.check()
            return rig
        except ScannerError as e:
            raise ScannerError(f"calibration file {path}: {e}") from None
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as e:
            raise ScannerError(f"calibration file {path} is incomplete or malformed ({type(e).__name__}: {e}); "
                               f"write it again with 'scanner calibrate ...' or import it with "
                               f"'scanner calibration import'") from None

