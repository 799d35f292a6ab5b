"""The turntable prior of the pose graph, from what the rig's calibration measured (never from a simulator).

Consecutive turntable views are related by a rotation about the calibrated
axis; :func:`scanner.registration.multiview.register_views` adds that as
odometry edges whose uncertainty is set here, from evidence about *this* rig:

* **about the axis** (``turntable_sigma_deg``, between consecutive views): the
  turntable calibration compares the board's fitted angles with the reported
  ones (``quality["turntable"]["angle_error_rms_deg"]``): that scatter is the
  stage's positioning error as the calibration saw it (with the board-pose
  noise, so an upper bound). Without it, the repeatability the rig file states
  (``[scan] turntable_repeatability_deg``, a datasheet figure). The firmware's
  step resolution adds its quantisation, ``step / sqrt(12)`` per position.
  Two independent positions separate consecutive views: times ``sqrt(2)``.
* **tilt and translation** (how far the motion departs from a rotation about
  the calibrated axis): the axis fit's corner residuals
  (``quality["turntable"]["residual_rms_mm"]``), as a translation and as a tilt
  over ``reference_radius_m``.

Floors keep the prior from claiming more than ICP can check (0.02 deg about
the axis, 0.01 deg of tilt, 0.2 mm). With no evidence at all, the defaults of
:class:`~scanner.registration.multiview.RegistrationOptions` apply and the
source says so.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from scanner.registration.multiview import RegistrationOptions

_DEFAULTS = RegistrationOptions()


@dataclass(frozen=True)
class TurntablePrior:
    """Odometry uncertainties for :class:`RegistrationOptions`, and where they came from."""

    turntable_sigma_deg: float
    turntable_tilt_sigma_deg: float
    turntable_sigma_m: float
    source: str

    def options(self, **overrides) -> RegistrationOptions:
        return RegistrationOptions(turntable_sigma_deg=self.turntable_sigma_deg,
                                   turntable_tilt_sigma_deg=self.turntable_tilt_sigma_deg,
                                   turntable_sigma_m=self.turntable_sigma_m, **overrides)


def turntable_prior(quality: Mapping | None, *, step_deg: float | None = None,
                    repeatability_deg: float | None = None, reference_radius_m: float = 0.1,
                    min_sigma_deg: float = 0.02, min_tilt_deg: float = 0.01,
                    min_sigma_m: float = 0.0002) -> TurntablePrior:
    """The prior from a rig calibration's ``quality`` dict, the firmware's step and a stated repeatability.

    Parameters
    ----------
    quality : mapping or None
        ``RigCalibration.quality`` (its ``"turntable"`` part is used).
    step_deg : float, optional
        The turntable's angular step (firmware resolution).
    repeatability_deg : float, optional
        Positioning repeatability stated in the rig file; used when the calibration measured none.
    """
    tt = dict((quality or {}).get("turntable") or {})
    sources = []
    position = tt.get("angle_error_rms_deg")
    if position is not None:
        sources.append(f"calibration angle scatter {float(position):.4f} deg")
    elif repeatability_deg is not None:
        position = float(repeatability_deg)
        sources.append(f"rig file repeatability {position:.4f} deg")
    quant = float(step_deg) / np.sqrt(12.0) if step_deg else 0.0
    if step_deg:
        sources.append(f"step {float(step_deg):.4f} deg")
    if position is None and not quant:
        sigma = _DEFAULTS.turntable_sigma_deg
    else:
        sigma = max(np.sqrt(2.0) * float(np.hypot(position or 0.0, quant)), min_sigma_deg)
    residual_mm = tt.get("residual_rms_mm")
    if residual_mm is not None:
        r = float(residual_mm) * 1e-3
        sources.append(f"axis fit residual {float(residual_mm):.4f} mm")
        tilt = max(float(np.degrees(np.arctan2(r, reference_radius_m))), min_tilt_deg)
        trans = max(r, min_sigma_m)
    else:
        tilt, trans = _DEFAULTS.turntable_tilt_sigma_deg, _DEFAULTS.turntable_sigma_m
    return TurntablePrior(float(sigma), float(tilt), float(trans),
                          ", ".join(sources) if sources else "defaults (the calibration measured nothing)")
