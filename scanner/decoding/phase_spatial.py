"""Spatial phase unwrapping, for single-frequency captures with no unwrapping code.

Some phase-shift data (many public three-step sets) come without a Gray code
or further frequencies, so the phase can only be unwrapped *spatially*, up to
one unknown multiple of 2 pi per connected region and only where the surface
is continuous. :func:`unwrap_least_squares` is the unweighted least-squares
method of Ghiglia and Romero (JOSA A 11, 1994): the unwrapped phase whose
gradient best matches the wrapped gradient of the data, found by solving a
Poisson equation with the discrete cosine transform (``scipy.fft``). It never
fails and is smooth, but where the wrapped gradient is inconsistent (shadows,
depth steps) it spreads the error instead of isolating it. Scanning with this
project's own sequences never needs it: they unwrap temporally
(:mod:`scanner.decoding.phase_shift`). Written here because neither numpy, scipy nor
the main OpenCV build has phase unwrapping (OpenCV's is in contrib).
"""

from __future__ import annotations

import numpy as np
from scipy import fft


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _divergence(gx: np.ndarray, gy: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Divergence of an edge field (Neumann boundaries): the adjoint of the forward differences, negated."""
    out = np.zeros(shape)
    out[:, :-1] += gx
    out[:, 1:] -= gx
    out[:-1, :] += gy
    out[1:, :] -= gy
    return out


def _poisson_dct(rho: np.ndarray) -> np.ndarray:
    """Solve ``laplacian(phi) = rho`` with Neumann boundaries (mean-zero solution)."""
    h, w = rho.shape
    eig = (2 * np.cos(np.pi * np.arange(h) / h) - 2)[:, None] + (2 * np.cos(np.pi * np.arange(w) / w) - 2)[None, :]
    eig[0, 0] = 1.0
    coeff = fft.dctn(rho, type=2, norm="ortho") / eig
    coeff[0, 0] = 0.0
    return fft.idctn(coeff, type=2, norm="ortho")


def unwrap_least_squares(phase: np.ndarray, mask: np.ndarray | None = None, *, iterations: int = 60,
                         tolerance: float = 1e-6) -> np.ndarray:
    """Least-squares unwrapped phase (see the module docstring).

    Without a mask this is the direct DCT solution. With one, the weighted
    problem (gradients to or from masked-out pixels carry no weight) is solved
    by conjugate gradients preconditioned with that DCT solver (Ghiglia and
    Romero's PCG), so the masked-out area does not flatten the result.

    Parameters
    ----------
    phase : (H, W) array
        Wrapped phase, radians.
    mask : (H, W) bool array, optional
        Pixels to use.
    iterations : int
        Conjugate-gradient iterations at most (masked problem).
    tolerance : float
        Stop when the residual falls below this fraction of the right-hand side.

    Returns
    -------
    (H, W) float64
        Unwrapped phase, defined up to a constant (only meaningful inside ``mask``).
    """
    p = np.asarray(phase, dtype=np.float64)
    if p.ndim != 2:
        raise ValueError(f"phase must be a 2-D image, got shape {p.shape}")
    dx = _wrap(np.diff(p, axis=1))
    dy = _wrap(np.diff(p, axis=0))
    if mask is None:
        return _poisson_dct(_divergence(dx, dy, p.shape))
    m = np.asarray(mask, bool)
    wx = (m[:, 1:] & m[:, :-1]).astype(np.float64)
    wy = (m[1:, :] & m[:-1, :]).astype(np.float64)

    def q(phi: np.ndarray) -> np.ndarray:          # the weighted (negative) Laplacian
        return -_divergence(wx * np.diff(phi, axis=1), wy * np.diff(phi, axis=0), p.shape)

    b = -_divergence(wx * dx, wy * dy, p.shape)
    x = np.zeros_like(p)
    r = b.copy()
    norm_b = np.linalg.norm(b)
    if norm_b == 0:
        return x
    z = -_poisson_dct(r)
    d = z.copy()
    rz = float(np.vdot(r, z))
    for _ in range(iterations):
        qd = q(d)
        alpha = rz / float(np.vdot(d, qd))
        x += alpha * d
        r -= alpha * qd
        if np.linalg.norm(r) <= tolerance * norm_b:
            break
        z = -_poisson_dct(r)
        rz_new = float(np.vdot(r, z))
        d = z + (rz_new / rz) * d
        rz = rz_new
    return x
