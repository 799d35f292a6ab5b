"""Measuring how many camera frames a projected pattern takes to appear.

A projector shows a new image some time after :meth:`Projector.show` returns
(compositor, projector electronics), and a camera may deliver frames exposed
before that. The measurement alternates full white and full black frames and
captures ``max_frames`` consecutive camera frames after each change; the
latency of one change is the index of the first captured frame from which
the image stays at its new level (within 10 % of the contrast, in every one of eight bands of
rows of the lit pixels: a rolling shutter shows a change in the lower rows a frame before the
upper ones, and a scan needs every row settled). Frame 0 is
the first frame captured after ``show()`` returned, so a latency of 0 means
the very next frame is usable: the value is the number of frames capture must
discard after each pattern (``settle_frames``).

Only the pixels the projector lights are looked at: a first white/black pair
finds them (those brightening by at least half the 99th percentile of the
change), so a projector covering part of the image still measures cleanly.
The result is the largest latency over all changes (a projector's latency jitters, and a frame
too few corrupts whole views while one too many only costs a frame of time); the spread is kept
as a quality figure. Hand-written because it is a few lines of statistics on
image means, tied to the device interfaces.

**Shown whole (no tearing).** A projector that swaps its image in the middle
of a refresh shows, for one refresh, the top of the new pattern over the bottom
of the old one. So the lit pixels are split into the two halves of the
projector's image (a frame lighting the top half finds them), each half is
followed on its own. A frame in which one half shows the new level while the
other still shows the old one is *torn*. Torn frames while a change settles are
counted (``torn_frames``; the window's ``vsync`` is recorded beside them). A
torn frame is never settled (settling is judged on every band of rows), and the
latency is the largest over the changes, so capture discards every torn frame
seen here; should one still fall at or after the frames capture discards (the
bands and the halves disagree), capture would store a mix of two patterns, and
that is an error saying what to do.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from calibration.errors import ScannerError
from calibration.rig_calibration import RigCalibration
from drivers.camera import Camera
from drivers.projector import Projector

log = logging.getLogger(__name__)

_SETTLED_FRACTION = 0.1        # a frame is settled within this fraction of the contrast of its final level


@dataclass(frozen=True)
class LatencyResult:
    """The measured projector latency.

    Attributes
    ----------
    frames : int
        Camera frames to discard after showing a pattern (the most any change needed).
    per_change_frames : tuple of int
        The latency of each white/black change, in the order measured.
    contrast : float
        Mean white minus mean black level over the lit pixels, in camera grey levels.
    lit_fraction : float
        Fraction of the image the projector lights.
    frame_period_s : float or None
        Median spacing of the camera's frame timestamps, when they advance.
    """

    frames: int
    per_change_frames: tuple[int, ...]
    contrast: float
    lit_fraction: float
    frame_period_s: float | None
    torn_frames: int | None = None          # frames mixing two patterns while settling (None: not checked)
    vsync: bool | None = None               # the projector presents with vsync (None: unknown)

    def quality(self) -> dict:
        """JSON-ready figures for ``RigCalibration.quality["projector_latency"]``."""
        return {"frames": self.frames, "per_change_frames": list(self.per_change_frames),
                "max_frames": max(self.per_change_frames), "contrast": self.contrast,
                "lit_fraction": self.lit_fraction, "frame_period_s": self.frame_period_s,
                "torn_frames": self.torn_frames, "vsync": self.vsync}

    def store_in(self, calibration: RigCalibration) -> None:
        """Set ``projector_latency_frames`` and the quality figures of ``calibration``."""
        calibration.projector_latency_frames = self.frames
        calibration.quality["projector_latency"] = self.quality()


def settle_frames(calibration: RigCalibration | None, *, default: int = 0) -> int:
    """Frames to discard after each pattern: the measured latency, else ``default``."""
    if calibration is None or calibration.projector_latency_frames is None:
        return default
    return int(calibration.projector_latency_frames)


def _grey(image: np.ndarray) -> np.ndarray:
    img = np.asarray(image, dtype=np.float32)
    return img.mean(axis=2) if img.ndim == 3 else img


def _burst(camera: Camera, n: int) -> tuple[list[np.ndarray], list[float], float]:
    """``n`` consecutive frames as float grey images, their timestamps and the pixel range."""
    frames = [camera.capture() for _ in range(n)]
    full_scale = 65535.0 if frames[0].image.dtype == np.uint16 else 255.0
    return [_grey(f.image) for f in frames], [f.timestamp_s for f in frames], full_scale


def _settled_index(levels: np.ndarray, final: np.ndarray, tolerance: float) -> int:
    """First index from which every level (frames x parts) is within ``tolerance`` of ``final``."""
    off = np.any(np.abs(levels - final) > tolerance, axis=-1) if levels.ndim > 1 else np.abs(levels - final) > tolerance
    return int(np.flatnonzero(off)[-1] + 1) if off.any() else 0


def _torn(levels: np.ndarray, old: np.ndarray, new: np.ndarray, tolerance: float) -> np.ndarray:
    """Indices of the frames in which one part shows the new level while another still shows the old."""
    at_new = np.abs(levels - new) <= tolerance
    at_old = np.abs(levels - old) <= tolerance
    return np.flatnonzero(at_new.any(axis=1) & at_old.any(axis=1))


def _halves(lit: np.ndarray, upper_lit: np.ndarray, dark: np.ndarray, p99: float):
    """The lit pixels lit by the top and by the bottom half of the projector's image (None if one is empty),
    from a frame of the top half lit (``upper_lit``) and one of black (``dark``)."""
    upper = lit & (upper_lit - dark > 0.5 * p99)
    lower = lit & ~upper
    if min(upper.sum(), lower.sum()) < 0.05 * lit.sum():
        log.info("projector latency: the camera does not see both halves of the projector's image; "
                 "tearing is not checked")
        return None
    return [upper, lower]


def _row_bands(lit: np.ndarray, count: int = 8) -> list[np.ndarray]:
    """Index arrays into ``image[lit]`` splitting the lit pixels into ``count`` bands of rows (equal counts)."""
    rows = np.nonzero(lit)[0]                      # row of each lit pixel, in the order image[lit] gives
    edges = np.quantile(rows, np.linspace(0, 1, count + 1))
    band = np.clip(np.searchsorted(edges, rows, side="right") - 1, 0, count - 1)
    return [np.flatnonzero(band == b) for b in range(count) if np.any(band == b)]


def measure_latency(camera: Camera, projector: Projector, *, cycles: int = 3, max_frames: int = 8,
                    min_contrast_fraction: float = 0.03, check_tearing: bool = True) -> LatencyResult:
    """Measure the camera frames between ``projector.show()`` and seeing the new image.

    Parameters
    ----------
    camera, projector : open devices
        The camera must see a surface lit by the projector (e.g. a white board).
    cycles : int
        Black-then-white cycles measured (after a white/black pair that finds the lit pixels).
    max_frames : int
        Frames captured after each change; must exceed the latency by at least 3.
    min_contrast_fraction : float
        Smallest white-black change accepted, as a fraction of the pixel range.
    check_tearing : bool
        Follow the two halves of the projector's image apart (one more burst).

    Raises
    ------
    ScannerError
        The camera does not see the projector, the image never settles within
        ``max_frames``, or frames capture would keep show a pattern torn.
    """
    if cycles < 1 or max_frames < 4:
        raise ValueError(f"need cycles >= 1 and max_frames >= 4, got {cycles} and {max_frames}")
    w, h = projector.resolution
    white = np.full((h, w), 255, np.uint8)
    black = np.zeros((h, w), np.uint8)

    projector.show(black)
    dark, _, _ = _burst(camera, max_frames)
    if check_tearing:                       # the top half of the projector's image alone
        top = black.copy()
        top[: h // 2] = 255
        projector.show(top)
        upper_lit = _burst(camera, max_frames)[0][-1]
    projector.show(white)
    bright, stamps, full_scale = _burst(camera, max_frames)
    change = bright[-1] - dark[-1]
    p99 = float(np.percentile(change, 99))
    if p99 < min_contrast_fraction * full_scale:
        raise ScannerError("the camera does not see the projector: point it at a white surface in the "
                           f"projector's light (white and black frames differ by only {p99:.1f} grey "
                           f"levels), check the projector is on and the exposure is not saturated")
    lit = change > 0.5 * p99
    bands = _row_bands(lit)                 # settling is judged on the worst band of rows (rolling shutters)
    parts = _halves(lit, upper_lit, dark[-1], p99) if check_tearing else None   # tearing: the projector's halves

    per_change: list[int] = []
    torn: list[np.ndarray] = []             # per change: the torn frames' indices
    contrasts = []
    part_finals = {} if parts is None else {"white": np.array([bright[-1][r].mean() for r in parts])}
    for _ in range(cycles):
        levels, finals = {}, {}
        for name, image in (("black", black), ("white", white)):     # the warm-up ended on white
            projector.show(image)
            grey, _, _ = _burst(camera, max_frames)
            band_levels = np.array([[g[lit][band].mean() for band in bands] for g in grey])   # (frames, bands)
            band_final = band_levels[-2:].mean(axis=0)
            finals[name] = float(np.mean(band_final))
            finals[name + "_levels"] = np.abs(band_levels - band_final).max(axis=1)   # the worst band of each frame
            if parts is not None:
                levels[name] = np.array([[g[r].mean() for r in parts] for g in grey])     # (frames, halves)
                levels[name + "_old"] = part_finals.get("white" if name == "black" else "black")
                part_finals[name] = np.median(levels[name][-2:], axis=0)
        contrast = finals["white"] - finals["black"]
        if contrast < 0.5 * p99:
            raise ScannerError(f"the projected white/black contrast dropped to {contrast:.1f} grey levels "
                               f"(from {p99:.1f}) during the measurement; keep the scene and lighting still "
                               f"and measure again")
        contrasts.append(contrast)
        tolerance = _SETTLED_FRACTION * contrast
        for name in ("black", "white"):
            k = _settled_index(finals[name + "_levels"], 0.0, tolerance)
            if k > max_frames - 3:
                raise ScannerError(f"the image did not settle within {max_frames} frames after a change "
                                   f"to {name}; raise max_frames (the projector or camera is slower)")
            per_change.append(k)
            old = levels.get(name + "_old")
            torn.append(_torn(levels[name], old, part_finals[name], tolerance) if parts is not None and old is not None
                        else np.array([], int))
    projector.blank()
    frames = int(max(per_change))
    steps = np.diff(np.asarray(stamps, dtype=float))
    period = float(np.median(steps)) if steps.size and np.median(steps) > 0 else None
    vsync = getattr(projector, "vsync", None)
    n_torn = int(sum(t.size for t in torn)) if parts is not None else None
    late = [(i, int(k)) for i, t in enumerate(torn) for k in t if k >= frames]
    if late:
        raise ScannerError(
            f"the projector shows patterns torn: {len(late)} frame(s) at or after the {frames} that capture "
            f"discards mixed the top of one pattern with the bottom of another (vsync "
            f"{'on' if vsync else 'off' if vsync is not None else 'unknown'}); enable vsync for the projector's "
            f"display (the graphics driver's or compositor's setting), or set [faults] settle_frames = "
            f"{max(per_change) + 1} in the rig file, and measure again")
    if n_torn:
        log.info("projector latency: %d torn frame(s) while patterns settled (vsync %s); none is kept", n_torn,
                 vsync)
    result = LatencyResult(frames, tuple(per_change), float(np.median(contrasts)), float(lit.mean()), period,
                           n_torn, vsync)
    log.info("projector latency: %d frame(s) (per change %s)", frames, per_change)
    return result
