"""Per-pixel fusion weights after Curless & Levoy (1996): how much each measurement counts in the TSDF.

A range measurement is less reliable where the surface is seen at a grazing
angle, far from the sensor, near the edge of the scan, or poorly decoded.
Every range source of this project already folds two of those into its
scan's ``confidence``: the decoder's confidence (stripe margin, stripe SNR,
the file's confidence) and the view angle (the incidence of the camera ray on
the surface, from the grid normals; for structured light also the
triangulation angle). :func:`fusion_weights` multiplies in the two that need
the whole scan:

* **distance to the scan's edge**: a ramp from 0 at the edge of the valid
  region (the scan's border, holes, depth steps) to 1 at ``edge_ramp_px``
  pixels in (Curless & Levoy's edge weighting): edge pixels are mixed pixels,
  half-lit stripes and silhouettes, and where two scans meet the ramp blends
  them instead of leaving a seam;
* **distance to the sensor**: ``(z_ref / z)^2`` (triangulation depth error
  grows with the square of the distance), ``z_ref`` the scan's median depth so
  that a scan's typical pixel keeps its confidence, capped at ``max_distance_gain``.

The result is passed to :meth:`scanner.fusion.tsdf.TsdfVolume.integrate` as
its per-pixel weight; integration itself does not decide weights.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from scanner.geometry.range_scan import RangeScan


@dataclass(frozen=True, kw_only=True)
class WeightOptions:
    """Settings of :func:`fusion_weights`.

    Attributes
    ----------
    edge_ramp_px : float
        Width of the edge ramp in pixels; 0 turns it off.
    distance : bool
        Apply the ``(z_ref / z)^2`` distance term.
    max_distance_gain : float
        Cap of the distance term (a pixel much nearer than the scan's median gains at most this).
    """

    edge_ramp_px: float = 3.0
    distance: bool = True
    max_distance_gain: float = 1.5

    def __post_init__(self) -> None:
        if self.edge_ramp_px < 0 or not self.max_distance_gain > 0:
            raise ValueError("edge_ramp_px must be >= 0 and max_distance_gain > 0")


def edge_distance_px(valid: np.ndarray) -> np.ndarray:
    """(H, W) float32: Euclidean distance of each valid pixel to the nearest invalid one (or the border)."""
    padded = np.pad(valid, 1, constant_values=False)
    return ndimage.distance_transform_edt(padded)[1:-1, 1:-1].astype(np.float32)


def fusion_weights(scan: RangeScan, *, options: WeightOptions = WeightOptions()) -> np.ndarray:
    """(H, W) float32 weights in [0, ``max_distance_gain``]: confidence x edge ramp x distance term."""
    w = np.where(scan.valid, scan.confidence, 0.0).astype(np.float32)
    if not scan.valid.any():
        return w
    if options.edge_ramp_px > 0:
        w *= np.clip(edge_distance_px(scan.valid) / options.edge_ramp_px, 0.0, 1.0)
    if options.distance:
        z = scan.depth
        z_ref = float(np.median(z[scan.valid]))
        with np.errstate(divide="ignore", invalid="ignore"):
            gain = np.where(scan.valid & (z > 0), (z_ref / np.where(z > 0, z, 1.0)) ** 2, 0.0)
        w *= np.minimum(gain, options.max_distance_gain).astype(np.float32)
    return w
