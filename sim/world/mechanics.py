"""The turntable's mechanics beyond a perfect rotation: axis wobble, eccentric runout, periodic drive error.

A real platform does not turn about one fixed line. Its bearing lets the axis tilt and shift a
little, and the tilt's direction turns with the balls' cage, slower than the platform (a ball
cage runs at about 0.4 of the shaft's speed), so the error is not a fixed offset that
calibration could absorb. With ``theta`` the platform's true angle and ``c(a) = (cos a, sin a, 0)``:

* wobble: the platform is tilted about the horizontal axis ``z x w`` by ``|w|`` with
  ``w(theta) = wobble * (c(rate * theta + phase) - c(phase))`` (zero at angle 0, at most twice
  ``turntable_wobble_deg``), pivoting on the axis at the platform's surface;
* runout: the axis is shifted horizontally by
  ``runout * (c(rate * theta + phase) - c(phase))``;
* the drive's periodic error (an eccentric gear or pulley): the platform lags or leads the motor
  by ``step_error * sin(2 pi motor / period)``.

:func:`rig_from_turntable` is exactly ``rotation_z(theta)`` when wobble and runout are zero
(the ideal rig's frames are unchanged, bit for bit).
"""

from __future__ import annotations

import numpy as np

from calibration import frames
from sim.rig_config import SimRigConfig

_WOBBLE_PHASE_DEG = 30.0
_RUNOUT_PHASE_DEG = 110.0


def _circle(rate: float, angle_deg: float, phase_deg: float) -> np.ndarray:
    a = np.deg2rad(rate * angle_deg + phase_deg)
    p = np.deg2rad(phase_deg)
    return np.array([np.cos(a) - np.cos(p), np.sin(a) - np.sin(p), 0.0])


def rig_from_turntable(config: SimRigConfig, true_angle_deg: float) -> np.ndarray:
    """The platform's pose in the rig frame (the turntable frame at true angle 0) at ``true_angle_deg``."""
    turn = frames.rotation_z(true_angle_deg)
    if config.turntable_wobble_deg == 0.0 and config.turntable_runout_mm == 0.0:
        return turn
    tilt = np.deg2rad(config.turntable_wobble_deg) * _circle(config.turntable_wobble_rate, true_angle_deg,
                                                             _WOBBLE_PHASE_DEG)
    pose = np.eye(4)
    amount = float(np.linalg.norm(tilt))
    if amount > 0:
        pose[:3, :3] = frames.rotation_about_axis(np.cross([0.0, 0.0, 1.0], tilt / amount), amount)
    pose[:3, 3] = 1e-3 * config.turntable_runout_mm * _circle(config.turntable_runout_rate, true_angle_deg,
                                                              _RUNOUT_PHASE_DEG)
    return pose @ turn


def turntable_from_rig(config: SimRigConfig, true_angle_deg: float) -> np.ndarray:
    """The inverse of :func:`rig_from_turntable` (exactly ``rotation_z(-theta)`` on a perfect axis)."""
    if config.turntable_wobble_deg == 0.0 and config.turntable_runout_mm == 0.0:
        return frames.rotation_z(-true_angle_deg)
    return frames.invert(rig_from_turntable(config, true_angle_deg))


def drive_error_deg(config: SimRigConfig, motor_deg: float) -> float:
    """The periodic error of the drive at motor position ``motor_deg`` (platform degrees)."""
    if config.turntable_step_error_deg == 0.0:
        return 0.0
    return float(config.turntable_step_error_deg
                 * np.sin(2 * np.pi * motor_deg / config.turntable_step_error_period_deg))
