"""Pinhole camera (and projector) model with OpenCV's lens distortion.

A projector is modelled as an inverse camera with the same parameters. The
distortion follows OpenCV's convention: coefficients ``(k1, k2, p1, p2[, k3[,
k4, k5, k6]])`` applied to normalised coordinates ``(x/z, y/z)``. Projection is
written in numpy (not ``cv2.projectPoints``) because the simulator and the
triangulation project millions of points whose derivatives they also need;
undistortion is OpenCV's iterative solver with a tight stopping criterion.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass, field

import cv2
import numpy as np

# Iterate until the reprojection error is below 1e-7 px (a handful of steps for mild distortion).
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-7)

# Pixel rays of the last few models, by their parameters (a process-wide cache beside each model's
# own): a process that opens the same calibration again, as a ``scanner batch`` worker does for
# every view task of a session, gets the rays without undistorting every pixel again (at 320x256
# that undistortion was half the CPU of a view's task). Keyed by the parameters, not the object,
# so a model whose K or dist changed gets its own rays. A few entries: 16 MB a 1280x1024 camera.
_RAYS_BY_PARAMETERS: OrderedDict[tuple, np.ndarray] = OrderedDict()
_RAYS_CACHE_ENTRIES = 4
_RAYS_LOCK = threading.Lock()


@dataclass(eq=False)
class CameraModel:
    """Intrinsics of a camera or projector.

    Parameters
    ----------
    width, height : int
        Image size in pixels; arrays of this device are ``(height, width)``.
    K : (3, 3) array
        Intrinsic matrix in pixels. Pixel centres are at integer coordinates
        (OpenCV convention): pixel ``(row, col)`` has centre ``(x=col, y=row)``.
    dist : (N,) array
        OpenCV distortion coefficients, N in {0, 4, 5, 8}.
    rms_px : float or None
        Reprojection RMS of the calibration that produced the model, if any.
    """

    width: int
    height: int
    K: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(5))
    rms_px: float | None = None

    def __post_init__(self) -> None:
        self.K = np.asarray(self.K, dtype=float).reshape(3, 3)
        self.dist = np.asarray(self.dist, dtype=float).ravel()
        if self.dist.size not in (0, 4, 5, 8):
            raise ValueError(f"dist must have 0, 4, 5 or 8 coefficients, got {self.dist.size}")
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        self._rays: np.ndarray | None = None

    @classmethod
    def from_fov(cls, width: int, height: int, *, hfov_deg: float,
                 dist: np.ndarray | None = None) -> CameraModel:
        """A model with square pixels, centred principal point and the given horizontal field of view."""
        f = (width / 2.0) / np.tan(np.deg2rad(hfov_deg) / 2.0)
        k = np.array([[f, 0, (width - 1) / 2.0], [0, f, (height - 1) / 2.0], [0, 0, 1]])
        return cls(width, height, k, np.zeros(5) if dist is None else dist)

    @property
    def shape(self) -> tuple[int, int]:
        """Array shape ``(height, width)`` of this device's images."""
        return (self.height, self.width)

    def _coefficients(self) -> np.ndarray:
        c = np.zeros(8)
        c[: self.dist.size] = self.dist
        return c

    def distort(self, xn: np.ndarray, yn: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Apply lens distortion to normalised coordinates."""
        k1, k2, p1, p2, k3, k4, k5, k6 = (float(c) for c in self._coefficients())
        r2 = xn * xn + yn * yn
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        if k4 or k5 or k6:
            radial /= 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
        xy = xn * yn
        xd = xn * radial + 2 * p1 * xy + p2 * (r2 + 2 * xn * xn)
        yd = yn * radial + p1 * (r2 + 2 * yn * yn) + 2 * p2 * xy
        return xd, yd

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project points in this device's frame.

        Parameters
        ----------
        points : (..., 3) array
            Points in the device frame (metres). float32 input is computed in
        float32 (ample for pixel coordinates), anything else in float64.

        Returns
        -------
        pixels : (..., 2) array
            ``(x, y)`` pixel coordinates (NaN behind the device).
        depth : (...) array
            The points' z coordinate.
        """
        p = np.asarray(points)
        if p.dtype != np.float32:
            p = p.astype(np.float64, copy=False)      # float32 stays float32 (half the memory traffic)
        z = p[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / z
        inv[~(z > 0)] = np.nan
        xd, yd = self.distort(p[..., 0] * inv, p[..., 1] * inv)
        fx, s, cx, fy, cy = (float(x) for x in (self.K[0, 0], self.K[0, 1], self.K[0, 2], self.K[1, 1], self.K[1, 2]))
        out = np.empty(p.shape[:-1] + (2,), p.dtype)
        out[..., 0] = fx * xd + s * yd + cx
        out[..., 1] = fy * yd + cy
        return out, z

    def undistort_pixels(self, pixels: np.ndarray) -> np.ndarray:
        """Normalised, undistorted coordinates ``(x/z, y/z)`` of pixel positions.

        Parameters
        ----------
        pixels : (..., 2) array
            ``(x, y)`` pixel coordinates.
        """
        pix = np.asarray(pixels, dtype=np.float64)
        shape = pix.shape
        flat = pix.reshape(-1, 1, 2)
        if not np.any(self.dist):
            kinv = np.linalg.inv(self.K)
            out = flat.reshape(-1, 2) @ kinv[:2, :2].T + kinv[:2, 2]
        else:
            undistort = getattr(cv2, "undistortPointsIter", None)  # OpenCV 4 spelling
            if undistort is not None:
                out = undistort(flat, self.K, self.dist, None, None, _UNDISTORT_CRITERIA)
            else:
                out = cv2.undistortPoints(flat, self.K, self.dist, None, None, None, _UNDISTORT_CRITERIA)
            out = out.reshape(-1, 2)
        return out.reshape(shape)

    def pixel_rays(self) -> np.ndarray:
        """Ray directions ``(x/z, y/z, 1)`` through every pixel centre, shape (H, W, 3), float32.

        Computed once per model (and shared by models with the same parameters in this process);
        read-only.
        """
        if self._rays is None:
            key = (int(self.width), int(self.height), self.K.tobytes(), self.dist.tobytes())
            with _RAYS_LOCK:
                rays = _RAYS_BY_PARAMETERS.get(key)
                if rays is not None:
                    _RAYS_BY_PARAMETERS.move_to_end(key)
            if rays is None:
                ys, xs = np.mgrid[0 : self.height, 0 : self.width].astype(np.float64)
                n = self.undistort_pixels(np.stack([xs, ys], axis=-1))
                rays = np.concatenate([n, np.ones(n.shape[:-1] + (1,))], axis=-1).astype(np.float32)
                rays.setflags(write=False)
                with _RAYS_LOCK:
                    _RAYS_BY_PARAMETERS[key] = rays
                    while len(_RAYS_BY_PARAMETERS) > _RAYS_CACHE_ENTRIES:
                        _RAYS_BY_PARAMETERS.popitem(last=False)
            self._rays = rays
        return self._rays

    def scaled(self, factor: float) -> CameraModel:
        """The same optics sampled at ``factor`` times the resolution."""
        w, h = int(round(self.width * factor)), int(round(self.height * factor))
        k = self.K.copy()
        k[0, :] *= w / self.width
        k[1, :] *= h / self.height
        k[0, 2] = (self.K[0, 2] + 0.5) * w / self.width - 0.5
        k[1, 2] = (self.K[1, 2] + 0.5) * h / self.height - 0.5
        return CameraModel(w, h, k, self.dist.copy())

    def to_dict(self) -> dict:
        """JSON-ready description (``K`` 3x3 in pixels, ``dist``, ``rms_px``)."""
        return {"width": int(self.width), "height": int(self.height), "K": self.K.tolist(),
                "dist": self.dist.tolist(), "rms_px": self.rms_px}

    def check(self) -> None:
        """Raise ValueError unless every number is usable: a whole positive image size, a finite ``K``
        with positive focal lengths and last row (0, 0, 1), finite distortion and RMS."""
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= value <= 1_000_000:
                raise ValueError(f"{name} {value!r} is not a whole number of pixels")
        if not (np.isfinite(self.K).all() and self.K[0, 0] > 0 and self.K[1, 1] > 0 and np.abs(self.K).max() < 1e8):
            raise ValueError(f"K must be finite with positive focal lengths, got {self.K.tolist()}")
        if not np.allclose(self.K[2], [0, 0, 1]):
            raise ValueError(f"K's last row must be 0 0 1, got {self.K[2].tolist()}")
        if not (np.isfinite(self.dist).all() and np.abs(self.dist).max(initial=0) < 1e8):
            raise ValueError(f"distortion coefficients that are not finite: {self.dist.tolist()}")
        if self.rms_px is not None and not (isinstance(self.rms_px, (int, float)) and np.isfinite(self.rms_px)
                                            and self.rms_px >= 0):
            raise ValueError(f"rms_px {self.rms_px!r} is not a number >= 0")

    @classmethod
    def from_dict(cls, d: dict) -> CameraModel:
        """The model a :meth:`to_dict` dictionary describes; ValueError, TypeError or KeyError if it is not one."""
        sizes = []
        for name in ("width", "height"):
            value = d[name]
            if isinstance(value, bool) or not isinstance(value, (int, float)) or value != int(value):
                raise ValueError(f"{name} {value!r} is not a whole number of pixels")
            sizes.append(int(value))
        model = cls(sizes[0], sizes[1], np.array(d["K"], dtype=float), np.array(d.get("dist", []), dtype=float),
                    d.get("rms_px"))
        model.check()
        return model
