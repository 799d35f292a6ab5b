"""Range scans: the organised 3D measurements of one view, from any range source.

A range scan keeps the sensor's pixel grid (arrays of shape (H, W)), so that
fusion can integrate it projectively and neighbours are known for normals.
Structured light, stereo, depth cameras and laser sweeps all produce this type.
"""

from __future__ import annotations

import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from calibration import frames
from calibration.atomic_io import atomic_path
from calibration.camera_model import CameraModel
from calibration.errors import ScannerError


@dataclass(eq=False)
class RangeScan:
    """Points measured from one viewpoint.

    Attributes
    ----------
    points : (H, W, 3) float32
        Points in the sensor (camera) frame, metres; NaN where ``valid`` is False.
    valid : (H, W) bool
    confidence : (H, W) float32
        In [0, 1]; 0 where invalid. Used as the fusion weight.
    normals : (H, W, 3) float32
        Unit normals in the sensor frame, pointing towards the sensor.
    camera : CameraModel
        The sensor whose pixel grid the arrays follow.
    turntable_from_camera : (4, 4) array
        The view's pose: sensor frame to turntable (object) frame.
    angle_deg : float
        Turntable angle reported when the view was captured.
    colour : (H, W, 3) float32 or None
        The surface's linear RGB reflectance seen by each pixel (relative, see
        :mod:`scanner.geometry.surface_colour`), NaN where unknown; None: no colour.
    """

    points: np.ndarray
    valid: np.ndarray
    confidence: np.ndarray
    normals: np.ndarray
    camera: CameraModel
    turntable_from_camera: np.ndarray = field(default_factory=lambda: np.eye(4))
    angle_deg: float = 0.0
    colour: np.ndarray | None = None

    def __post_init__(self) -> None:
        h, w = self.camera.shape
        arrays = [("points", self.points, (3,)), ("valid", self.valid, ()),
                  ("confidence", self.confidence, ()), ("normals", self.normals, (3,))]
        if self.colour is not None:
            arrays.append(("colour", self.colour, (3,)))
        for name, arr, tail in arrays:
            if arr.shape != (h, w) + tail:
                raise ValueError(f"RangeScan.{name} has shape {arr.shape}, expected {(h, w) + tail}")

    @property
    def count(self) -> int:
        return int(self.valid.sum())

    @property
    def depth(self) -> np.ndarray:
        """(H, W) z coordinate in the sensor frame; 0 where invalid."""
        return np.where(self.valid, self.points[..., 2], 0.0).astype(np.float32)

    def masked(self, keep: np.ndarray) -> RangeScan:
        """A copy keeping only pixels where ``keep`` (H, W) is True."""
        valid = self.valid & keep
        pts = np.where(valid[..., None], self.points, np.nan).astype(np.float32)
        colour = None if self.colour is None else np.where(valid[..., None], self.colour, np.nan).astype(np.float32)
        return RangeScan(pts, valid, np.where(valid, self.confidence, 0).astype(np.float32),
                         np.where(valid[..., None], self.normals, 0).astype(np.float32),
                         self.camera, self.turntable_from_camera.copy(), self.angle_deg, colour)

    def with_pose(self, turntable_from_camera: np.ndarray) -> RangeScan:
        return RangeScan(self.points, self.valid, self.confidence, self.normals, self.camera,
                         np.asarray(turntable_from_camera, dtype=float), self.angle_deg, self.colour)

    def with_colour(self, colour: np.ndarray | None) -> RangeScan:
        """The same scan with per-pixel ``colour`` (H, W, 3) (NaN where unknown; None removes it)."""
        return RangeScan(self.points, self.valid, self.confidence, self.normals, self.camera,
                         self.turntable_from_camera, self.angle_deg,
                         None if colour is None else np.asarray(colour, dtype=np.float32))

    def world_points(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Valid points, normals (turntable frame) and confidences, as flat arrays."""
        t = self.turntable_from_camera
        return (frames.apply(t, self.points[self.valid].astype(np.float64)),
                frames.rotate(t, self.normals[self.valid].astype(np.float64)),
                self.confidence[self.valid])

    def save(self, path: str | os.PathLike) -> None:
        """Write as an ``.npz`` file, atomically; only the valid pixels' values are stored."""
        v = self.valid
        extra = {} if self.colour is None else {"colour": self.colour[v]}
        with atomic_path(path) as tmp:
            np.savez(tmp, valid_bits=np.packbits(v), shape=np.array(v.shape),
                     points=self.points[v], confidence=self.confidence[v], normals=self.normals[v],
                     camera_K=self.camera.K, camera_dist=self.camera.dist,
                     camera_size=np.array([self.camera.width, self.camera.height]),
                     turntable_from_camera=self.turntable_from_camera, angle_deg=np.array(self.angle_deg), **extra)

    @classmethod
    def load(cls, path: str | os.PathLike) -> RangeScan:
        try:
            with np.load(Path(path)) as z:
                cam = CameraModel(int(z["camera_size"][0]), int(z["camera_size"][1]), z["camera_K"],
                                  z["camera_dist"])
                shape = tuple(int(x) for x in z["shape"])
                valid = np.unpackbits(z["valid_bits"], count=shape[0] * shape[1]).reshape(shape).astype(bool)
                points = np.full(shape + (3,), np.nan, np.float32)
                normals = np.zeros(shape + (3,), np.float32)
                confidence = np.zeros(shape, np.float32)
                points[valid], normals[valid], confidence[valid] = z["points"], z["normals"], z["confidence"]
                colour = None
                if "colour" in z.files:
                    colour = np.full(shape + (3,), np.nan, np.float32)
                    colour[valid] = z["colour"]
                return cls(points, valid, confidence, normals, cam, z["turntable_from_camera"],
                           float(z["angle_deg"]), colour)
        except (OSError, KeyError, ValueError, zipfile.BadZipFile) as e:
            raise ScannerError(f"cannot read range scan {path}: {e}; re-run the stage that wrote it") from None
