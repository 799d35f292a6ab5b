"""Laser-stripe extraction: one sub-pixel stripe position per image row, whole image at once.

The stripe of a (roughly vertical) laser sheet crosses each image row at most
once on a convex surface, so the finder works per row, vectorised over all rows:

1. **Signal** (:func:`laser_signal`): laser-on minus laser-off, in fractions of
   full scale; for colour images the laser's channel. Without a laser-off frame
   (e.g. the desktop-turntable captures) the background is removed with a
   horizontal morphological top-hat (the image minus its grey opening by a
   ``background_px``-wide segment), which keeps ridges narrower than that.
2. **Threshold** from the row's noise: ``max(min_level, min_snr * sigma)``
   where ``sigma`` is the row's robust standard deviation (1.4826 x MAD,
   from about 128 columns).
3. **Peak**: the strongest pixel among the ``allowed`` ones (the caller's mask
   of pixels whose triangulated point lies in the working volume; everything
   if none). The peak's *run* is the contiguous stretch of pixels above
   ``max(window_fraction * peak, 3 sigma)`` containing it.
4. **Sub-pixel centre**: ``"centroid"`` (default) is the centre of mass of
   ``signal - level`` over the run (robust to saturated, flat-topped stripes);
   ``"gaussian"`` fits a parabola to the log of the three samples around the
   peak (exact for a Gaussian profile; falls back to the centroid when the top
   is flat or a neighbour is not positive).
5. **Rejection**: a row is dropped if its run is wider than ``max_width_px``
   (glare, a blurred reflection), or if another allowed peak outside the run
   (more than ``secondary_gap_px`` away) exceeds ``secondary_fraction`` of the
   first: an interreflection can be brighter than the true stripe, and once the
   working-volume mask has removed what is inconsistent with the laser plane
   there is no safe way to tell which of two strong peaks is real, so the row
   is given up rather than risk an outlier.
6. **Confidence** per row in [0, 1]: ``(peak - threshold) / threshold``, clipped.

Hand-written because OpenCV has no sub-pixel ridge finder for this case and the
row-wise formulation vectorises to a few whole-image numpy operations.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

METHODS = ("centroid", "gaussian")


@dataclass(frozen=True)
class StripeOptions:
    """Options of :func:`find_stripe` (levels in fractions of full scale).

    Attributes
    ----------
    method : {"centroid", "gaussian"}
    min_snr : float
        The peak must exceed this many noise sigmas of its row.
    min_level : float
        ... and this absolute level.
    window_fraction : float
        The centroid's run is where the signal exceeds this fraction of the peak.
    max_width_px : float
        Rows whose run is wider are rejected.
    secondary_fraction : float
        Rows with another peak above this fraction of the first are rejected.
    secondary_gap_px : int
        Pixels next to the run (this many) are not counted as a second peak.
    """

    method: str = "centroid"
    min_snr: float = 6.0
    min_level: float = 0.04
    window_fraction: float = 0.3
    max_width_px: float = 30.0
    secondary_fraction: float = 0.5
    secondary_gap_px: int = 3

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"stripe method must be one of {METHODS}, got {self.method!r}")
        if not 0 < self.window_fraction < 1 or not 0 < self.secondary_fraction <= 1:
            raise ValueError("window_fraction must be in (0, 1) and secondary_fraction in (0, 1]")


@dataclass(frozen=True, eq=False)
class Stripe:
    """The stripe found in one image.

    Attributes
    ----------
    columns : (H,) float64
        Sub-pixel column (x, pixel centres at integers) per row; NaN where none.
    peak : (H,) float32
        Peak signal per row (fraction of full scale).
    width_px : (H,) int
        Run length per row (0 where none).
    confidence : (H,) float32
        In [0, 1]; 0 where no stripe.
    rejected : (H,) bool
        Rows where a stripe was detected but rejected (too wide or ambiguous).
    """

    columns: np.ndarray
    peak: np.ndarray
    width_px: np.ndarray
    confidence: np.ndarray
    rejected: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        return np.isfinite(self.columns)

    @property
    def count(self) -> int:
        return int(self.valid.sum())

    def pixels(self) -> tuple[np.ndarray, np.ndarray]:
        """``(xy, confidence)``: the valid stripe positions as (N, 2) ``(x, y)`` and their confidences."""
        rows = np.flatnonzero(self.valid)
        return np.column_stack([self.columns[rows], rows.astype(np.float64)]), self.confidence[rows]


def _full_scale(image: np.ndarray) -> float:
    if image.dtype == np.uint8:
        return 255.0
    if image.dtype == np.uint16:
        return 65535.0
    return 1.0


def _channel(image: np.ndarray, channel: int | None) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim == 3:
        img = img[..., channel] if channel is not None else img.mean(axis=2)
    return img.astype(np.float32)


def laser_signal(on: np.ndarray, off: np.ndarray | None = None, *, channel: int | None = None,
                 background_px: int = 15) -> np.ndarray:
    """The laser's light alone, (H, W) float32 in fractions of full scale.

    Parameters
    ----------
    on, off : (H, W) or (H, W, 3) arrays
        Laser-on and laser-off frames of the same scene; ``off`` None estimates
        the background with a horizontal top-hat of width ``background_px``.
    channel : int, optional
        Colour images: the laser's channel (1 is green in RGB and BGR alike);
        None averages the channels.
    """
    scale = np.float32(1.0 / _full_scale(np.asarray(on)))
    a = _channel(on, channel)
    if off is not None:
        if np.shape(off) != np.shape(on):
            raise ValueError(f"laser-on {np.shape(on)} and laser-off {np.shape(off)} frames differ in shape")
        return (a - _channel(off, channel)) * scale
    kernel = np.ones((1, int(background_px) | 1), np.uint8)
    return cv2.morphologyEx(a, cv2.MORPH_TOPHAT, kernel) * scale


def row_noise(signal: np.ndarray) -> np.ndarray:
    """Robust standard deviation (1.4826 x MAD) of each row, from about 128 of its columns; (H,) float32."""
    step = max(1, signal.shape[1] // 128)        # about 128 samples per row
    sample = signal[:, ::step]
    med = np.median(sample, axis=1, keepdims=True)
    return (1.4826 * np.median(np.abs(sample - med), axis=1)).astype(np.float32)


def find_stripe(signal: np.ndarray, *, allowed: np.ndarray | None = None,
                options: StripeOptions = StripeOptions()) -> Stripe:
    """Find the laser stripe in each row of a laser signal image.

    Parameters
    ----------
    signal : (H, W) float array
        From :func:`laser_signal`.
    allowed : (H, W) bool array, optional
        Pixels where the stripe may be (e.g. whose point on the laser plane lies
        in the working volume); peaks elsewhere are ignored.
    options : StripeOptions
    """
    sig = np.asarray(signal, dtype=np.float32)
    h, w = sig.shape
    rows = np.arange(h)
    noise = row_noise(sig)
    masked = sig if allowed is None else np.where(allowed, sig, np.float32(0.0))
    peak_col = np.argmax(masked, axis=1)
    peak = masked[rows, peak_col]
    thresh = np.maximum(np.float32(options.min_level), np.float32(options.min_snr) * noise)
    detected = peak > thresh

    level = np.maximum(np.float32(options.window_fraction) * peak, 3 * noise)
    # Everything about the run happens in a window around the peak: a run reaching the window's
    # edge is wider than ``max_width_px`` and rejected anyway.
    k = int(np.ceil(options.max_width_px)) + 1
    offsets = np.arange(-k, k + 1)
    cols = peak_col[:, None] + offsets
    inside = (cols >= 0) & (cols < w)
    win = np.where(inside, masked[rows[:, None], np.clip(cols, 0, w - 1)], np.float32(0.0))
    above = win > level[:, None]
    left = np.cumprod(above[:, k::-1], axis=1).sum(axis=1)       # run length from the peak leftwards
    right = np.cumprod(above[:, k:], axis=1).sum(axis=1)
    in_run = (offsets >= 1 - left[:, None]) & (offsets <= right[:, None] - 1)
    width = left + right - 1
    weight = np.where(in_run, win - level[:, None], np.float32(0.0))
    wsum = weight.sum(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        centre = peak_col + (weight * offsets.astype(np.float32)).sum(axis=1) / wsum
    centre = np.where(wsum > 0, centre, peak_col).astype(np.float64)
    if options.method == "gaussian":
        centre = _log_parabola(masked, peak_col, centre)

    # Secondary peaks: the strongest allowed pixel away from the run (and ``secondary_gap_px`` beyond).
    gap = int(options.secondary_gap_px)
    lo = (peak_col - left + 1 - gap)[:, None]
    hi = (peak_col + right - 1 + gap)[:, None]
    xs = np.arange(w)[None, :]
    second = np.where((xs >= lo) & (xs <= hi), np.float32(0.0), masked).max(axis=1)
    ambiguous = (second > options.secondary_fraction * peak) & (second > thresh)
    too_wide = width > options.max_width_px
    rejected = detected & (ambiguous | too_wide)
    ok = detected & ~rejected

    with np.errstate(divide="ignore", invalid="ignore"):
        conf = np.clip((peak - thresh) / thresh, 0.0, 1.0)
    return Stripe(columns=np.where(ok, centre, np.nan), peak=np.where(ok, peak, 0).astype(np.float32),
                  width_px=np.where(ok, width, 0), confidence=np.where(ok, conf, 0).astype(np.float32),
                  rejected=rejected)


def _log_parabola(sig: np.ndarray, peak_col: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Vertex of a parabola through the logs of the three samples around each row's peak."""
    h, w = sig.shape
    rows = np.arange(h)
    c = np.clip(peak_col, 1, w - 2)
    a, b, d = sig[rows, c - 1], sig[rows, c], sig[rows, c + 1]
    good = (a > 0) & (b > 0) & (d > 0) & (peak_col >= 1) & (peak_col <= w - 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        la, lb, ld = np.log(a), np.log(b), np.log(d)
        denom = la - 2 * lb + ld
        delta = 0.5 * (la - ld) / denom
    good &= (denom < 0) & (np.abs(delta) <= 1.0) & (b > a) & (b > d)
    return np.where(good, c + delta, fallback)
