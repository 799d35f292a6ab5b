"""The camera model's projection of one point, compiled, for the per-pixel and per-voxel kernels.

:meth:`calibration.camera_model.CameraModel.project` projects arrays with numpy;
the triangulation and the TSDF integration need the same projection inside
their compiled loops (numba: see those modules for why). :func:`project_point`
performs numpy's operations in numpy's order, in the precision of the
constants: float32 constants give what ``project`` gives for float32 points
(numpy rounds each Python-float coefficient to float32), float64 constants what
it gives for float64 points; so the kernels reproduce the array code bit for bit.
"""

from __future__ import annotations

import numba
import numpy as np

from calibration.camera_model import CameraModel


def projection_constants(model: CameraModel, dtype=np.float32) -> tuple:
    """The constants of ``model``'s projection in ``dtype`` for :func:`project_point`.

    A tuple (a value, so compiled loops keep it in registers) of (k1, k2, k3, k4, k5, k6,
    2 p1, p1, p2, 2 p2, fx, skew, cx, fy, cy, has k4-k6, 1, 2, NaN).
    """
    k1, k2, p1, p2, k3, k4, k5, k6 = (float(c) for c in model._coefficients())
    fx, s, cx, fy, cy = (float(x) for x in (model.K[0, 0], model.K[0, 1], model.K[0, 2], model.K[1, 1],
                                            model.K[1, 2]))
    values = np.array([k1, k2, k3, k4, k5, k6, 2 * p1, p1, p2, 2 * p2, fx, s, cx, fy, cy,
                       1.0 if (k4 or k5 or k6) else 0.0, 1.0, 2.0, np.nan], dtype)
    return tuple(values.tolist()) if dtype == np.float64 else tuple(np.float32(v) for v in values)


@numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
def project_point(c, x, y, z):
    """Pixel ``(x, y)`` of a point in the device frame (NaN behind it), as ``CameraModel.project``."""
    one, two = c[16], c[17]
    inv = one / z if z > 0 else c[18]
    xn = x * inv
    yn = y * inv
    r2 = xn * xn + yn * yn
    radial = one + r2 * (c[0] + r2 * (c[1] + r2 * c[2]))
    if c[15] != 0:
        radial /= one + r2 * (c[3] + r2 * (c[4] + r2 * c[5]))
    xy = xn * yn
    xd = xn * radial + c[6] * xy + c[8] * (r2 + two * xn * xn)
    yd = yn * radial + c[7] * (r2 + two * yn * yn) + c[9] * xy
    return c[10] * xd + c[11] * yd + c[12], c[13] * yd + c[14]
