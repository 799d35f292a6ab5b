"""The stereo benchmark's data: the Middlebury pairs in ../shared/data/stereo and the synthetic tuning pairs
(layered scenes, and the piecewise-planar ones)."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from tests.paths import SHARED_DATA

DATA = SHARED_DATA / "stereo"

#: name: left, right, ground truth, its scale, disparity range (max exclusive, a multiple of 16 for SGBM).
MIDDLEBURY = {
    "tsukuba": ("tsukuba/scene1.row3.col3.ppm", "tsukuba/scene1.row3.col4.ppm", "tsukuba/truedisp.row3.col3.pgm", 16, 16),
    "venus": ("venus/im2.png", "venus/im6.png", "venus/disp2.pgm", 8, 32),
    "teddy": ("teddy/im2.png", "teddy/im6.png", "teddy/disp2.pgm", 4, 64),
}
#: The pairs the defaults were tuned on (with the synthetic ones); the others are reported.
TUNING = ("tsukuba",)


@dataclass(eq=False)
class Pair:
    name: str
    left: np.ndarray          # RGB or grey
    right: np.ndarray
    truth: np.ndarray         # float32 disparity, 0 = unknown
    max_disp: int
    left_path: Path | None = None
    right_path: Path | None = None


def middlebury(name: str) -> Pair:
    l, r, g, scale, m = MIDDLEBURY[name]
    left = cv2.imread(str(DATA / l), cv2.IMREAD_COLOR)[..., ::-1].copy()
    right = cv2.imread(str(DATA / r), cv2.IMREAD_COLOR)[..., ::-1].copy()
    truth = cv2.imread(str(DATA / g), cv2.IMREAD_UNCHANGED).astype(np.float32) / scale
    return Pair(name, left, right, truth, m, DATA / l, DATA / r)


def synthetic(seed: int) -> Pair:
    from tests.scanner.stereo.synth import Layer, render_pair

    rng = np.random.default_rng(seed)
    h, w = 180, 240
    layers = [Layer(float(rng.uniform(4, 10)), float(rng.uniform(-0.02, 0.02)), float(rng.uniform(-0.02, 0.02)),
                    seed=seed * 10, texture_px=float(rng.uniform(1.2, 3)))]
    for k in range(4):
        x0, y0 = rng.uniform(0, 0.7) * w, rng.uniform(0, 0.7) * h
        size = rng.uniform(0.2, 0.45)
        kind = {"box": (x0, y0, x0 + size * w, y0 + size * h)} if k % 2 == 0 else \
            {"disc": (x0 + 0.2 * w, y0 + 0.2 * h, 0.5 * size * h)}
        layers.append(Layer(float(rng.uniform(12, 30)), float(rng.uniform(-0.03, 0.03)), float(rng.uniform(-0.03, 0.03)),
                            seed=seed * 10 + k + 1, texture_px=float(rng.uniform(1.2, 3)),
                            contrast=float(rng.uniform(0.3, 1.0)), **kind))
    p = render_pair(layers, (h, w), seed=seed, noise=2.0, gain_right=float(rng.uniform(0.85, 1.1)))
    return Pair(f"synthetic{seed}", p.left, p.right, np.where(p.disparity > 0, p.disparity, 0).astype(np.float32), 48)


def planar(seed: int) -> Pair:
    """A random piecewise-planar colour scene: slanted, often weakly textured planes with occlusions
    (:mod:`tests.scanner.stereo.planar_scenes`), the tuning data's stand-in for scenes like Teddy."""
    from tests.scanner.stereo.planar_scenes import scene

    s = scene(seed)
    return Pair(f"planar{seed}", s.left, s.right, s.disparity, s.max_disp)


#: Seeds of the piecewise-planar tuning scenes.
PLANAR_SEEDS = tuple(range(1, 17))


def score(disparity: np.ndarray, truth: np.ndarray) -> dict:
    """Middlebury figures over the pixels with known truth; unmatched pixels count as bad."""
    known = truth > 0
    err = np.abs(disparity - truth)
    unmatched = ~np.isfinite(disparity)
    return {"bad1": float(np.mean((unmatched | (err > 1.0))[known])),
            "bad2": float(np.mean((unmatched | (err > 2.0))[known])),
            "avg_error": float(np.mean(err[known & ~unmatched])) if (known & ~unmatched).any() else float("nan"),
            "matched": float(np.mean(~unmatched[known]))}
