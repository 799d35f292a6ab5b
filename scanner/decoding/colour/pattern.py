"""The one-shot colour stripe pattern: vertical stripes of the eight binary RGB colours.

Each stripe's colour is its left neighbour's XORed with a *transition*
``t in {1..7}`` (which channels change), taken from a De Bruijn sequence of
order 3 over those 7 symbols (Zhang, Curless & Seitz 2002), so any 3
consecutive transitions occur once in the pattern and no two neighbours share
a colour. The decoder is :mod:`scanner.decoding.colour.decode`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def de_bruijn(k: int, n: int) -> np.ndarray:
    """The lexicographically least De Bruijn sequence B(k, n) (length k**n), symbols 0..k-1.

    The standard Lyndon-word (Fredricksen-Kessler-Maiorana) construction.
    """
    a = [0] * (k * n)
    out: list[int] = []

    def db(t: int, p: int) -> None:
        if t > n:
            if n % p == 0:
                out.extend(a[1:p + 1])
        else:
            a[t] = a[t - p]
            db(t + 1, p)
            for j in range(a[t - p] + 1, k):
                a[t] = j
                db(t + 1, t)

    db(1, 1)
    return np.array(out, dtype=np.int64)


@dataclass(frozen=True, eq=False)
class ColourStripeSequence:
    """A one-shot pattern of vertical colour stripes, ``stripe_px`` projector pixels wide.

    Attributes
    ----------
    width, height : int
        Projector image size.
    stripe_px : int
    colours : (N, 3) uint8
        Each stripe's colour, channels 0/1 in RGB order.
    """

    width: int
    height: int
    stripe_px: int
    colours: np.ndarray

    @property
    def count(self) -> int:
        return len(self.colours)

    @property
    def transitions(self) -> np.ndarray:
        """(N-1, 3) int8: the change of each channel (-1, 0, +1) from stripe i to stripe i+1."""
        return np.diff(self.colours.astype(np.int8), axis=0)

    @property
    def boundary_x(self) -> np.ndarray:
        """(N-1,) projector column of the boundary after stripe i (pixel centres at integers)."""
        return (np.arange(1, self.count) * self.stripe_px - 0.5).astype(np.float64)

    def image(self) -> np.ndarray:
        """The pattern as an (height, width, 3) uint8 RGB image."""
        stripe = np.minimum(np.arange(self.width) // self.stripe_px, self.count - 1)
        row = self.colours[stripe] * np.uint8(255)
        return np.ascontiguousarray(np.broadcast_to(row, (self.height, self.width, 3)))


def mixed_transitions(count: int, *, start_colour: tuple[int, int, int] = (1, 1, 1), seed: int = 0,
                      tries: int = 200) -> np.ndarray:
    """``count`` transitions (1..7) in which every 3 consecutive ones occur once, mixed for decoding.

    A walk through the De Bruijn graph of B(7, 3) that never repeats a window and, unlike the
    lexicographically least sequence (which opens with a long run of blue-only flips), never takes
    the same transition twice in a row and never makes a black stripe (a stripe that shows the
    surface nothing). Randomised with a fixed ``seed``; restarts until a walk is long enough
    (there are 7*6*6 = 252 windows without a repeat, minus those through black).
    """
    rng = np.random.default_rng(seed)
    for _ in range(tries):
        seq: list[int] = []
        used: set[tuple[int, int, int]] = set()
        colour = int(start_colour[0]) << 2 | int(start_colour[1]) << 1 | int(start_colour[2])
        while len(seq) < count:
            options = [t for t in rng.permutation(7) + 1
                       if (not seq or t != seq[-1]) and colour ^ t != 0
                       and (len(seq) < 2 or (seq[-2], seq[-1], t) not in used)]
            if not options:
                break
            t = int(options[0])
            if len(seq) >= 2:
                used.add((seq[-2], seq[-1], t))
            seq.append(t)
            colour ^= t
        if len(seq) == count:
            return np.array(seq, np.int64)
    raise ValueError(f"no mixed colour-stripe sequence of {count} transitions found; use wider stripes")


def colour_stripe_sequence(width: int, height: int, *, stripe_px: int = 8, mixed: bool = False,
                           start_colour: tuple[int, int, int] = (1, 1, 1)) -> ColourStripeSequence:
    """The colour stripe pattern for a ``width`` x ``height`` projector.

    Transitions are the first ones of the lexicographically least De Bruijn sequence B(7, 3), or
    with ``mixed`` those of :func:`mixed_transitions` (on the simulated rig the mixed walk decoded
    fewer pixels, 82% against 86% over three views of the multi-coloured vase, though with fewer
    wrong ones).
    """
    if stripe_px < 2:
        raise ValueError(f"stripe_px must be at least 2, got {stripe_px}")
    n = -(-width // stripe_px)
    limit = 7 * 6 * 6 - 36 if mixed else 343          # windows without repeats (about 1/7 pass black)
    if n - 1 > limit:
        raise ValueError(f"{n} stripes need more than the {limit + 1} a De Bruijn B(7, 3) pattern "
                         f"has; use wider stripes (stripe_px > {stripe_px})")
    if mixed:
        symbols = mixed_transitions(n - 1, start_colour=start_colour)
    else:
        symbols = de_bruijn(7, 3)[:n - 1] + 1          # transitions 1..7 (which channels flip)
    bits = ((symbols[:, None] >> np.array([2, 1, 0])) & 1).astype(np.uint8)
    colours = np.empty((n, 3), np.uint8)
    colours[0] = start_colour
    for i in range(n - 1):
        colours[i + 1] = colours[i] ^ bits[i]
    return ColourStripeSequence(int(width), int(height), int(stripe_px), colours)

