"""A rig: the devices of one scanner, opened and closed together."""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from typing import Protocol, Self

import numpy as np

from calibration.rig_calibration import RigCalibration
from drivers.camera import Camera
from drivers.laser import LineLaser
from drivers.projector import Projector
from drivers.turntable import Turntable


class GroundTruth(Protocol):
    """What a simulated rig knows and a real one cannot: for tests and reports only.

    Reconstruction code never receives this object.
    """

    def object_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """The object as placed: vertices (N, 3) in the turntable frame and triangles (M, 3)."""

    def calibration(self) -> RigCalibration:
        """The true geometry of the rig."""

    def turntable_angle_deg(self) -> float:
        """The platform's true current angle."""

    def surface_albedo(self, points: np.ndarray) -> np.ndarray:
        """The object's true linear RGB albedo (N, 3) at points (N, 3) of its surface (turntable frame)."""


@dataclass(eq=False)
class Rig:
    """The devices of a rig and what the rig says about its own geometry.

    ``calibration`` is what the rig provides (a calibration file, a device's
    factory calibration); ``ground_truth`` exists only for simulated rigs.
    ``camera`` is the main camera; ``cameras`` holds any further ones by name
    (e.g. ``"right"`` of a stereo pair, posed by ``calibration.stereo``).
    ``with rig:`` opens every device and closes them all in reverse order,
    also when opening one of them fails.
    """

    camera: Camera
    projector: Projector | None = None
    turntable: Turntable | None = None
    laser: LineLaser | None = None
    calibration: RigCalibration | None = None
    ground_truth: GroundTruth | None = None
    description: dict = field(default_factory=dict)
    cameras: dict[str, Camera] = field(default_factory=dict)
    #: Who places the calibration board (``scanner.rig_calibration.session.BoardOperator``); None: nobody.
    operator: object | None = None

    def devices(self) -> list:
        return [d for d in (self.camera, *self.cameras.values(), self.projector, self.turntable, self.laser)
                if d is not None]

    def __enter__(self) -> Self:
        self._stack = contextlib.ExitStack()
        try:
            for d in self.devices():
                self._stack.enter_context(d)
        except BaseException:
            self._stack.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self._stack.close()
