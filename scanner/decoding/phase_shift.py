"""N-step phase-shifting structured light: patterns and the sequence that describes them.

Each axis (projector columns, optionally rows) is coded by ``steps`` (N >= 3)
sinusoids of period ``period_px`` projector pixels, shifted by 2 pi / N each.
A camera pixel's wrapped phase comes from the N readings independently of its
albedo, the ambient light and (after a linear response) the contrast, and is a
continuous projector coordinate: sub-pixel by construction. The phase repeats
every period, so it is *unwrapped* by one of two schemes:

``"gray"``: complementary Gray code (Zhang, Q. et al., "Robust and efficient
    multi-frequency temporal phase unwrapping...", and "Complementary Gray-code"
    phase unwrapping, Opt. Lasers Eng. 2014). A Gray code of stripes *half* a
    period wide is projected (each bit with its inverse, decoded by
    :func:`scanner.decoding.graycode.decode_gray_code`). Its stripe index ``V`` gives two
    fringe orders: ``K1 = V >> 1`` (edges at the phase wraps) and
    ``K2 = (V + 1) >> 1`` (edges half a period away from the wraps). Near a wrap
    (phase within a quarter period of it) ``K2`` is used, elsewhere ``K1``; so
    a code edge blurred or misplaced by up to a quarter period never causes a
    2 pi jump, unlike plain Gray-code unwrapping.
``"temporal"``: hierarchical multi-frequency unwrapping. Periods grow by at
    most ``ratio`` up to one longer than the projector (its phase is absolute);
    each finer phase is unwrapped with the next coarser one. Pixels whose levels
    disagree by more than a quarter period are rejected rather than unwrapped
    wrongly. The coarse levels use ``coarse_steps`` shifts: their error only has
    to stay well below a period of the next finer level.

Phase convention: pattern value ``0.5 + 0.5 cos(2 pi (x + 0.5) / T - 2 pi n / N)``
at projector pixel ``x`` (pixel centres at integers), so phase wraps fall on
pixel boundaries, where the Gray-code stripes change.

Response: camera readings are compared with a sinusoid, so a non-linear
projector distorts the phase (harmonics of order N - 1 and N + 1 survive N-step
decoding). A known projector gamma (``RigCalibration.projector_gamma``) is
*pre-distorted* into the patterns (``projector_gamma=``, or a measured curve
``projector_response=``; the inverses are those of
:mod:`calibration.projector_response`); a known camera
response is undone when decoding (:class:`scanner.decoding.phase_decode.PhaseDecodeOptions`).
With neither known, more steps help: with a gamma-2.2 camera the systematic
error is 0.09 px at N = 4 but 0.005 px at N = 8 (period 16 px), which is why
the default is N = 8.

Period: the default 8 px suits the simulated rig (about 9 camera pixels a
period at 1280x1024; measured median errors 0.022 px at 8 px, 0.036 px at
16 px, noise-limited). The phase noise scales with the period, but a period
much under ~3 camera pixels loses its modulation to the camera's pixel area
and blur: for a camera coarser than the projector choose 16 px or more.

The decoder is :func:`scanner.decoding.phase_decode.decode_phase_shift`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from calibration.projector_response import compensate, linearising_lut
from scanner.decoding.graycode import GrayCodeSequence, PatternSpec, bits_for

UNWRAPPINGS = ("gray", "temporal")


@dataclass(frozen=True)
class PhaseSpec:
    """What one pattern of a phase-shift sequence shows.

    Attributes
    ----------
    name : str
        E.g. ``"white"``, ``"col_p0_s2"`` (level 0, step 2), ``"col_bit3_inv"``.
    kind : {"white", "black", "phase", "gray"}
    axis : {"col", "row"} or None
    level : int
        Phase: index into the axis's periods (0 = finest). Otherwise -1.
    step : int
        Phase: shift index n of 2 pi n / steps. Otherwise -1.
    bit : int
        Gray: bit index (0 = least significant). Otherwise -1.
    inverted : bool
    """

    name: str
    kind: str
    axis: str | None = None
    level: int = -1
    step: int = -1
    bit: int = -1
    inverted: bool = False


@dataclass(eq=False)
class PhaseShiftSequence:
    """The patterns of a phase-shift sequence for one projector.

    Build with :func:`phase_shift_sequence`.

    Attributes
    ----------
    width, height : int
        Projector resolution.
    steps : int
        Phase shifts of the finest level.
    coarse_steps : int
        Phase shifts of the coarser levels (temporal unwrapping).
    period_px : float
        The finest period, projector pixels.
    unwrapping : {"gray", "temporal"}
    axes : tuple of str
        ``("col",)`` or ``("col", "row")``.
    periods_px : dict of str to tuple of float
        Per axis, the periods from finest to coarsest (one for Gray unwrapping).
    projector_gamma : float or None
        Pre-distortion: pattern value = linear ** (1 / gamma).
    projector_response : (256,) array or None
        Pre-distortion by a measured curve (linear light per pattern value,
        increasing); takes precedence over ``projector_gamma``.
    xor_base_bit : int or None
        Gray unwrapping: the Gray bits are XOR codes with this base bit (see
        :mod:`scanner.decoding.graycode`), for scenes with interreflections.
    specs : list of PhaseSpec
    """

    width: int
    height: int
    steps: int
    coarse_steps: int
    period_px: float
    unwrapping: str
    axes: tuple[str, ...]
    periods_px: dict[str, tuple[float, ...]]
    projector_gamma: float | None
    specs: list[PhaseSpec]
    projector_response: np.ndarray | None = None
    xor_base_bit: int | None = None

    def __len__(self) -> int:
        return len(self.specs)

    def axis_length(self, axis: str) -> int:
        return self.width if axis == "col" else self.height

    def steps_of(self, level: int) -> int:
        return self.steps if level == 0 else self.coarse_steps

    def stripe_count(self, axis: str) -> int:
        """Gray unwrapping: number of half-period stripes along ``axis``."""
        return math.ceil(self.axis_length(axis) / (self.period_px / 2))

    def index(self, name: str) -> int:
        return self._by_name()[name]

    def _by_name(self) -> dict[str, int]:
        cache = self.__dict__.get("_names")
        if cache is None:
            cache = self.__dict__["_names"] = {s.name: i for i, s in enumerate(self.specs)}
        return cache

    def gray_sequence(self) -> GrayCodeSequence:
        """The white, black and Gray-bit patterns as a :class:`GrayCodeSequence` over stripes.

        Its "projector" is ``stripe_count("col")`` x ``stripe_count("row")``
        stripes, so :func:`scanner.decoding.graycode.decode_gray_code` on the matching
        frames (:meth:`gray_frame_indices`) returns stripe indices.
        """
        specs = [PatternSpec(s.name, s.axis if s.kind == "gray" else None, s.bit, s.inverted)
                 for s in self.specs if s.kind in ("white", "black", "gray")]
        rows = self.stripe_count("row") if "row" in self.axes else 2
        return GrayCodeSequence(self.stripe_count("col"), rows, specs, self.xor_base_bit)

    def gray_frame_indices(self) -> list[int]:
        return [i for i, s in enumerate(self.specs) if s.kind in ("white", "black", "gray")]

    def image(self, index: int) -> np.ndarray:
        """The (height, width) uint8 image of pattern ``index``."""
        s = self.specs[index]
        if s.kind in ("white", "black"):
            return np.full((self.height, self.width), 255 if s.kind == "white" else 0, np.uint8)
        x = np.arange(self.axis_length(s.axis))
        if s.kind == "phase":
            period = self.periods_px[s.axis][s.level]
            n = self.steps_of(s.level)
            linear = 0.5 + 0.5 * np.cos(2 * np.pi * (x + 0.5) / period - 2 * np.pi * s.step / n)
            line = self._predistort(linear)
        else:
            stripe = (x // (self.period_px / 2)).astype(np.int64)
            code = stripe ^ (stripe >> 1)
            bit = (code >> s.bit) & 1
            if self.xor_base_bit is not None and s.bit > self.xor_base_bit:
                bit ^= (code >> self.xor_base_bit) & 1
            line = np.where(bit.astype(bool) ^ s.inverted, 255, 0).astype(np.uint8)
        if s.axis == "col":
            return np.broadcast_to(line[None, :], (self.height, self.width)).copy()
        return np.broadcast_to(line[:, None], (self.height, self.width)).copy()

    def _predistort(self, linear: np.ndarray) -> np.ndarray:
        """uint8 pattern values that make the projector emit ``linear`` light (0..1)."""
        if self.projector_response is not None:
            return linearising_lut(self.projector_response)[np.round(255.0 * linear).astype(np.uint8)]
        if self.projector_gamma is not None:
            return compensate(linear, self.projector_gamma)
        return np.round(255.0 * linear).astype(np.uint8)

    def images(self) -> list[np.ndarray]:
        return [self.image(i) for i in range(len(self))]


def temporal_periods(length: int, period_px: float, ratio: float) -> tuple[float, ...]:
    """Periods from ``period_px`` up to one of at least ``length + period_px``, growing by <= ``ratio``.

    The coarsest period exceeds the axis by one finest period, so its phase is
    absolute with a margin; the levels are spaced evenly in log.
    """
    longest = length + period_px
    levels = math.ceil(math.log(longest / period_px) / math.log(ratio) - 1e-9)
    r = (longest / period_px) ** (1.0 / levels)
    return tuple(float(period_px * r**i) for i in range(levels + 1))


def phase_shift_sequence(width: int, height: int, *, steps: int = 8, period_px: float = 8.0,
                         unwrapping: str = "gray", rows: bool = True, coarse_steps: int = 4,
                         ratio: float = 12.0, projector_gamma: float | None = None,
                         projector_response: np.ndarray | None = None,
                         xor_base_bit: int | None = None) -> PhaseShiftSequence:
    """The phase-shift sequence for a ``width`` x ``height`` projector.

    Parameters
    ----------
    width, height : int
        Projector resolution.
    steps : int
        Phase shifts (N >= 3) of the finest period.
    period_px : float
        Finest period in projector pixels; for Gray unwrapping an even integer >= 4.
    unwrapping : {"gray", "temporal"}
    rows : bool
        Also code the projector rows.
    coarse_steps : int
        Shifts of the coarser periods of temporal unwrapping (>= 3).
    ratio : float
        Temporal unwrapping: largest ratio between consecutive periods (> 1).
    projector_gamma : float or None
        The projector's gamma (linear light = (value / 255) ** gamma); patterns are
        pre-distorted so that the projected *light* is sinusoidal.
    projector_response : (256,) array or None
        A measured response (``RigCalibration.projector_response``: linear light
        per pattern value); used instead of ``projector_gamma`` when given.
    xor_base_bit : int or None
        Gray unwrapping: project the Gray bits as XOR codes with this base bit
        (its stripes are ``2 ** (xor_base_bit + 1) * period_px / 2`` pixels
        wide; choose them at least a few camera pixels wide).

    Returns
    -------
    PhaseShiftSequence
        White, black, then per axis the phase patterns (finest level first) and,
        for Gray unwrapping, the Gray bits (most significant first, each followed
        by its inverse).
    """
    if width < 2 or height < 2:
        raise ValueError(f"projector resolution must be at least 2x2, got {width}x{height}")
    if steps < 3 or coarse_steps < 3:
        raise ValueError(f"phase shifting needs at least 3 steps, got steps={steps}, coarse_steps={coarse_steps}")
    if unwrapping not in UNWRAPPINGS:
        raise ValueError(f"unwrapping must be one of {UNWRAPPINGS}, got {unwrapping!r}")
    if unwrapping == "gray" and not (period_px >= 4 and float(period_px) % 2 == 0):
        raise ValueError(f"Gray-code unwrapping needs an even integer period >= 4 px, got {period_px}")
    if not ratio > 1:
        raise ValueError(f"ratio must exceed 1, got {ratio}")
    if projector_gamma is not None and not projector_gamma > 0:
        raise ValueError(f"projector_gamma must be positive, got {projector_gamma}")
    axes = ("col", "row") if rows else ("col",)
    specs = [PhaseSpec("white", "white"), PhaseSpec("black", "black")]
    periods: dict[str, tuple[float, ...]] = {}
    for axis in axes:
        n = width if axis == "col" else height
        periods[axis] = (temporal_periods(n, period_px, ratio) if unwrapping == "temporal"
                         else (float(period_px),))
        for level in range(len(periods[axis])):
            for step in range(steps if level == 0 else coarse_steps):
                specs.append(PhaseSpec(f"{axis}_p{level}_s{step}", "phase", axis, level=level, step=step))
        if unwrapping == "gray":
            stripes = math.ceil(n / (period_px / 2))
            for bit in reversed(range(bits_for(stripes))):
                specs.append(PhaseSpec(f"{axis}_bit{bit}", "gray", axis, bit=bit))
                specs.append(PhaseSpec(f"{axis}_bit{bit}_inv", "gray", axis, bit=bit, inverted=True))
    if xor_base_bit is not None:
        if unwrapping != "gray":
            raise ValueError("XOR codes are for the Gray code of Gray unwrapping; use unwrapping='gray'")
        least = min(bits_for(math.ceil((width if a == "col" else height) / (period_px / 2))) for a in axes)
        if not 0 <= xor_base_bit < least - 1:
            raise ValueError(f"xor_base_bit must be a bit below the most significant one, got {xor_base_bit}")
    if projector_response is not None and np.asarray(projector_response).shape != (256,):
        raise ValueError("projector_response must have 256 entries, one per pattern value")
    return PhaseShiftSequence(width, height, steps, coarse_steps, float(period_px), unwrapping, axes,
                              periods, projector_gamma, specs,
                              None if projector_response is None else np.asarray(projector_response, float),
                              xor_base_bit)
