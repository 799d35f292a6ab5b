"""The calibration of a structured-light turntable rig, and its JSON file.

The file is human-readable JSON with a format version and units, so other tools
can read it. Frames are those of :mod:`calibration.frames`.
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
    """

    camera: CameraModel
    projector: CameraModel | None = None
    camera_from_projector: np.ndarray = field(default_factory=lambda: np.eye(4))
    camera_from_base: np.ndarray = field(default_factory=lambda: np.eye(4))
    source: str = "unknown"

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
        }

    @classmethod
    def from_dict(cls, d: dict) -> "RigCalibration":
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
        )

    def save(self, path: str | os.PathLike) -> None:
        """Write the calibration as JSON, atomically."""
        write_text_atomic(Path(path), json.dumps(self.to_dict(), indent=2))

    @classmethod
    def load(cls, path: str | os.PathLike) -> "RigCalibration":
        try:
            d = json.loads(Path(path).read_text())
        except FileNotFoundError:
            raise ScannerError(f"calibration file {path} does not exist") from None
        except (OSError, ValueError) as e:
            raise ScannerError(f"cannot read calibration file {path}: {e}") from None
        return cls.from_dict(d)

