"""A lens the estimators do not share: higher-order radial, growing decentring and thin-prism distortion.

Calibration (:mod:`calibration.intrinsics`, :class:`calibration.camera_model.CameraModel`) fits
OpenCV's five coefficients ``k1 k2 p1 p2 k3``. A real lens is not exactly that: its radial
profile has higher orders, its decentring grows with the field, and a lens or sensor tilted in
its mount adds thin-prism terms. The simulated lens has all three, on normalised coordinates
``(x, y) = (X/Z, Y/Z)``, ``r2 = x^2 + y^2``::

    R  = 1 + k1 r2 + k2 r2^2 + k3 r2^3 + k4 r2^4
    T  = 1 + p3 r2                                      (decentring growing with the field)
    xd = x R + T (2 p1 x y + p2 (r2 + 2 x^2)) + s1 r2 + s2 r2^2
    yd = y R + T (p1 (r2 + 2 y^2) + 2 p2 x y) + s3 r2 + s4 r2^2

(Brown-Conrady with the decentring's radial factor and the thin-prism terms of Weng, Cohen and
Herniou 1992), then ``u = fx xd + skew yd + cx``, ``v = fy yd + cy``. The terms ``k4``, ``p3``
and ``s1..s4`` are outside the five-coefficient family, so calibration fits an approximation,
as it does on real lenses, and keeps a systematic residual field.

The renderer traces each pixel's ray through this lens: :meth:`SimLens.pixel_rays` inverts the
distortion by Newton's method (vectorised, analytic 2x2 Jacobian; converged to 1e-12 in
normalised units) and caches the rays, which depend only on the lens. What a report calls the
*true calibration* of such a device is :meth:`SimLens.fitted_model`: the least-squares best fit
of the estimators' model to the true lens over a grid covering the image (principal point,
focal lengths and the five coefficients free, the device frame fixed), with its residual field
(:class:`LensFit`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from calibration.camera_model import CameraModel

_NEWTON_STEPS = 12
_FIT_GRID = (41, 33)       # columns x rows of the best-fit grid over the image


@dataclass(frozen=True)
class LensDistortion:
    """Coefficients of the simulated lens (normalised coordinates; see the module docstring).

    Attributes
    ----------
    radial : (k1, k2, k3, k4)
    decentring : (p1, p2, p3)
    prism : (s1, s2, s3, s4)
    """

    radial: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    decentring: tuple[float, float, float] = (0.0, 0.0, 0.0)
    prism: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for name, n in (("radial", 4), ("decentring", 3), ("prism", 4)):
            value = tuple(float(v) for v in getattr(self, name))
            if len(value) != n:
                raise ValueError(f"lens {name} needs {n} coefficients, got {len(value)}")
            object.__setattr__(self, name, value)

    @property
    def is_zero(self) -> bool:
        return not any(self.radial + self.decentring + self.prism)

    def distort(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distorted normalised coordinates of ideal ones (any equal shapes)."""
        k1, k2, k3, k4 = self.radial
        p1, p2, p3 = self.decentring
        s1, s2, s3, s4 = self.prism
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * (k3 + r2 * k4)))
        grow = 1 + p3 * r2
        xy = x * y
        xd = x * radial + grow * (2 * p1 * xy + p2 * (r2 + 2 * x * x)) + r2 * (s1 + s2 * r2)
        yd = y * radial + grow * (p1 * (r2 + 2 * y * y) + 2 * p2 * xy) + r2 * (s3 + s4 * r2)
        return xd, yd

    def jacobian(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(dxd/dx, dxd/dy, dyd/dx, dyd/dy)`` at ideal normalised coordinates."""
        k1, k2, k3, k4 = self.radial
        p1, p2, p3 = self.decentring
        s1, s2, s3, s4 = self.prism
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * (k3 + r2 * k4)))
        d_radial = k1 + r2 * (2 * k2 + r2 * (3 * k3 + r2 * 4 * k4))       # dR / d(r2)
        grow = 1 + p3 * r2
        tx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        ty = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        px = s1 + 2 * s2 * r2                                                # d(prism x) / d(r2)
        py = s3 + 2 * s4 * r2
        xx = radial + 2 * x * x * d_radial + grow * (2 * p1 * y + 6 * p2 * x) + 2 * x * (p3 * tx + px)
        xy_ = 2 * x * y * d_radial + grow * (2 * p1 * x + 2 * p2 * y) + 2 * y * (p3 * tx + px)
        yx = 2 * x * y * d_radial + grow * (2 * p1 * x + 2 * p2 * y) + 2 * x * (p3 * ty + py)
        yy = radial + 2 * y * y * d_radial + grow * (6 * p1 * y + 2 * p2 * x) + 2 * y * (p3 * ty + py)
        return xx, xy_, yx, yy

    def undistort(self, xd: np.ndarray, yd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ideal normalised coordinates of distorted ones (Newton's method, float64)."""
        xd = np.asarray(xd, np.float64)
        yd = np.asarray(yd, np.float64)
        x, y = xd.copy(), yd.copy()
        if self.is_zero:
            return x, y
        for _ in range(_NEWTON_STEPS):
            fx, fy = self.distort(x, y)
            ex, ey = fx - xd, fy - yd
            a, b, c, d = self.jacobian(x, y)
            det = a * d - b * c
            dx = (d * ex - b * ey) / det
            dy = (a * ey - c * ex) / det
            x -= dx
            y -= dy
            if max(float(np.abs(dx).max(initial=0.0)), float(np.abs(dy).max(initial=0.0))) < 1e-13:
                break
        return x, y


@dataclass(frozen=True)
class LensFit:
    """The best fit of the estimators' model to a lens, and what it leaves.

    Attributes
    ----------
    model : CameraModel
        Five-coefficient OpenCV model (``rms_px`` holds the fit's RMS).
    rms_px, max_px : float
        Residual (true pixel minus model pixel) over the fit grid.
    grid_xy : (R, C, 2) float64
        Pixel positions of the grid.
    residual_xy : (R, C, 2) float64
        The residual field there (px).
    """

    model: CameraModel
    rms_px: float
    max_px: float
    grid_xy: np.ndarray = field(repr=False)
    residual_xy: np.ndarray = field(repr=False)

    def summary(self) -> dict:
        """JSON-ready figures: RMS, max, and the field on a coarse 5x4 grid (px)."""
        r, c = self.residual_xy.shape[:2]
        rows = np.linspace(0, r - 1, 4).round().astype(int)
        cols = np.linspace(0, c - 1, 5).round().astype(int)
        return {"rms_px": round(self.rms_px, 5), "max_px": round(self.max_px, 5),
                "field_px": [[[round(float(v), 4) for v in self.residual_xy[i, j]] for j in cols] for i in rows],
                "field_at_xy": [[[round(float(v), 1) for v in self.grid_xy[i, j]] for j in cols] for i in rows]}


class SimLens:
    """A camera or projector lens of the simulator: intrinsic matrix and :class:`LensDistortion`.

    The interface the renderer and the ground truth use is the one of
    :class:`~calibration.camera_model.CameraModel` (``width``, ``height``, ``shape``, ``K``,
    ``project``, ``undistort_pixels``, ``pixel_rays``, ``scaled``); the estimators never see it.
    """

    def __init__(self, width: int, height: int, K: np.ndarray, distortion: LensDistortion) -> None:
        self.width, self.height = int(width), int(height)
        self.K = np.asarray(K, dtype=float).reshape(3, 3)
        self.distortion = distortion
        self._rays: np.ndarray | None = None
        self._fit: LensFit | None = None

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    @property
    def rms_px(self) -> None:
        return None

    def _key(self) -> tuple:
        return (self.width, self.height, tuple(self.K.ravel().round(12)), self.distortion)

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixel ``(x, y)`` (..., 2) and depth of points (..., 3) in the device frame (NaN behind it)."""
        p = np.asarray(points)
        if p.dtype != np.float32:
            p = p.astype(np.float64, copy=False)
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / z
        inv[~(z > 0)] = np.nan
        xd, yd = self.distortion.distort(p[..., 0] * inv, p[..., 1] * inv)
        k = self.K
        out = np.empty(p.shape[:-1] + (2,), p.dtype)
        out[..., 0] = k[0, 0] * xd + k[0, 1] * yd + k[0, 2]
        out[..., 1] = k[1, 1] * yd + k[1, 2]
        return out, z

    def undistort_pixels(self, pixels: np.ndarray) -> np.ndarray:
        """Ideal normalised ``(x/z, y/z)`` of pixel positions (..., 2)."""
        pix = np.asarray(pixels, dtype=np.float64)
        k = self.K
        yd = (pix[..., 1] - k[1, 2]) / k[1, 1]
        xd = (pix[..., 0] - k[0, 2] - k[0, 1] * yd) / k[0, 0]
        x, y = self.distortion.undistort(xd, yd)
        return np.stack([x, y], axis=-1)

    def pixel_rays(self) -> np.ndarray:
        """Rays ``(x/z, y/z, 1)`` of every pixel centre, (H, W, 3) float32, cached (read-only)."""
        if self._rays is None:
            self._rays = _pixel_rays(self._key(), self)
        return self._rays

    def scaled(self, factor: float) -> SimLens:
        """The same lens sampled at ``factor`` times the resolution (pixel centres kept consistent)."""
        w, h = round(self.width * factor), round(self.height * factor)
        k = self.K.copy()
        k[0, :] *= w / self.width
        k[1, :] *= h / self.height
        k[0, 2] = (self.K[0, 2] + 0.5) * w / self.width - 0.5
        k[1, 2] = (self.K[1, 2] + 0.5) * h / self.height - 0.5
        return SimLens(w, h, k, self.distortion)

    def fit(self) -> LensFit:
        """The best fit of OpenCV's five-coefficient model to this lens (cached)."""
        if self._fit is None:
            self._fit = _fit(self._key(), self)
        return self._fit

    def fitted_model(self) -> CameraModel:
        """The estimators' model closest to this lens: what calibration can at best recover."""
        f = self.fit().model
        return CameraModel(f.width, f.height, f.K.copy(), f.dist.copy(), rms_px=f.rms_px)


#: Rays and fits depend only on the lens: kept across renderers and rigs of one design (small LRU-like caches).
_RAYS: dict[tuple, np.ndarray] = {}
_FITS: dict[tuple, LensFit] = {}


def _pixel_rays(key: tuple, lens: SimLens) -> np.ndarray:
    rays = _RAYS.get(key)
    if rays is None:
        ys, xs = np.mgrid[0 : lens.height, 0 : lens.width].astype(np.float64)
        n = lens.undistort_pixels(np.stack([xs, ys], axis=-1))
        rays = np.concatenate([n, np.ones(n.shape[:-1] + (1,))], axis=-1).astype(np.float32)
        rays.setflags(write=False)
        if len(_RAYS) >= 6:
            _RAYS.pop(next(iter(_RAYS)))
        _RAYS[key] = rays
    return rays


def _fit(key: tuple, lens: SimLens) -> LensFit:
    cached = _FITS.get(key)
    if cached is not None:
        return cached
    cols, rows = _FIT_GRID
    gx, gy = np.meshgrid(np.linspace(0, lens.width - 1, cols), np.linspace(0, lens.height - 1, rows))
    grid = np.stack([gx, gy], axis=-1)
    ideal = lens.undistort_pixels(grid).reshape(-1, 2)
    points = np.column_stack([ideal, np.ones(len(ideal))])
    target = grid.reshape(-1, 2)
    k0 = lens.K
    skew = float(k0[0, 1])
    x0 = np.array([k0[0, 0], k0[1, 1], k0[0, 2], k0[1, 2], *lens.distortion.radial[:2],
                   *lens.distortion.decentring[:2], lens.distortion.radial[2]])

    def model(x: np.ndarray) -> CameraModel:
        k = np.array([[x[0], skew, x[2]], [0.0, x[1], x[3]], [0.0, 0.0, 1.0]])
        return CameraModel(lens.width, lens.height, k, x[4:9])

    def residual(x: np.ndarray) -> np.ndarray:
        return (model(x).project(points)[0] - target).ravel()

    sol = least_squares(residual, x0, x_scale=np.r_[x0[:4].clip(1.0), np.full(5, 0.01)], method="lm",
                        xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=4000)
    best = model(sol.x)
    res = target - best.project(points)[0]          # true pixel minus model pixel
    norm = np.linalg.norm(res, axis=1)
    best.rms_px = float(np.sqrt(np.mean(norm**2)))
    fit = LensFit(best, best.rms_px, float(norm.max()), grid, res.reshape(rows, cols, 2))
    if len(_FITS) >= 16:
        _FITS.pop(next(iter(_FITS)))
    _FITS[key] = fit
    return fit
