"""Window (block) matching: the seeds' local method, winner-take-all over a window cost.

Costs (:mod:`scanner.stereo.costs`): SAD, SSD, NCC, or census Hamming distances summed over the
window. Its failure modes, shown in the tests: on untextured surfaces every disparity costs the
same (the winner is noise; the left-right check and the distinctiveness confidence expose it);
near occlusion edges the window straddles two depths and the foreground "fattens"; on repetitive
texture several disparities tie and the winner jumps between periods.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from scanner.stereo import refine
from scanner.stereo.costs import box_sum, cost_volume
from scanner.stereo.disparity import DisparityMap, check_pair, check_range


@dataclass(frozen=True)
class BlockOptions:
    """Options of :func:`match`.

    Attributes
    ----------
    cost : {"sad", "ssd", "ncc", "census"}
    window : (int, int)
        Height and width of the matching window (odd).
    census_window : (int, int)
        Of the census signature (``cost="census"``).
    subpixel : {"parabola", "equiangular", "none"}
    lr_max_diff : float
        Left-right check tolerance (pixels); negative disables it.
    uniqueness : float
        Reject pixels whose runner-up cost is within this percentage of the best (0: off).
    speckle_size, speckle_diff : int, float
        Speckle removal (0: off).
    fill : bool
        Interpolate rejected pixels (marked ``filled``).
    """

    cost: str = "ncc"
    window: tuple[int, int] = (9, 9)
    census_window: tuple[int, int] = (5, 5)
    subpixel: str = "parabola"
    lr_max_diff: float = 1.0
    uniqueness: float = 0.0
    speckle_size: int = 0
    speckle_diff: float = 1.0
    fill: bool = False

    def __post_init__(self) -> None:
        if self.cost not in ("sad", "ssd", "ncc", "census"):
            raise ValueError(f"the block cost must be sad, ssd, ncc or census, got {self.cost!r}")


def match(left, right, *, min_disp: int = 0, max_disp: int = 64, options: BlockOptions = BlockOptions()
          ) -> DisparityMap:
    """Block matching of a rectified pair (left reference), winner-take-all."""
    a, b = check_pair(left, right)
    min_disp, max_disp = check_range(min_disp, max_disp, a.shape[1])
    timings: dict[str, float] = {}
    t = time.perf_counter()
    levels = max_disp - min_disp
    if options.cost == "census":
        cost = box_sum(cost_volume(a, b, cost="census", min_disp=min_disp, levels=levels,
                                   census_window=options.census_window),
                       options.window[0] // 2, options.window[1] // 2)
    else:
        cost = cost_volume(a, b, cost=options.cost, min_disp=min_disp, levels=levels, window=options.window)
    timings["cost"] = time.perf_counter() - t
    return refine.finish(cost, min_disp=min_disp, max_disp=max_disp, subpixel=options.subpixel,
                         lr_max_diff=options.lr_max_diff, uniqueness=options.uniqueness,
                         speckle_size=options.speckle_size, speckle_diff=options.speckle_diff, fill=options.fill,
                         timings=timings)
