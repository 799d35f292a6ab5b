"""Portable float maps (PFM), the Middlebury stereo benchmark's disparity format.

A PFM file is a text header ``Pf`` (one channel) or ``PF`` (three), then ``width height``,
then a scale whose sign gives the byte order (negative: little-endian) and whose magnitude
is free (Middlebury writes 1), each line ending in one newline; then float32 samples with
rows stored **bottom to top**. Unknown disparities are ``inf`` (Middlebury 2014); reading
turns every non-finite sample into NaN, this project's "unknown".
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from calibration.atomic_io import atomic_path
from calibration.errors import ScannerError

_HEADER = re.compile(rb"^(P[fF])\s+(\d+)\s+(\d+)\s+([-+0-9.eE]+)\s")


def write_pfm(path: str | os.PathLike, image: np.ndarray, *, little_endian: bool = True) -> None:
    """Write an (H, W) or (H, W, 3) array as PFM, atomically; NaN (unknown) is written as ``inf``."""
    a = np.asarray(image, dtype=np.float32)
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 3)):
        raise ValueError(f"PFM holds (H, W) or (H, W, 3) images, got shape {a.shape}")
    a = np.where(np.isnan(a), np.float32(np.inf), a)
    kind = b"Pf" if a.ndim == 2 else b"PF"
    h, w = a.shape[:2]
    header = kind + b"\n" + f"{w} {h}\n{-1.0 if little_endian else 1.0}\n".encode()
    body = np.flipud(a).astype("<f4" if little_endian else ">f4").tobytes()
    with atomic_path(path) as tmp:
        tmp.write_bytes(header + body)


def read_pfm(path: str | os.PathLike) -> np.ndarray:
    """The float32 image of a PFM file, rows top to bottom; non-finite samples become NaN."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ScannerError(f"cannot read {path}: {e.strerror or e}") from None
    m = _HEADER.match(data[:200])
    if m is None:
        raise ScannerError(f"{path} is not a PFM file (it should start with 'Pf' or 'PF', width, height, scale)")
    kind, w, h = m.group(1), int(m.group(2)), int(m.group(3))
    try:
        scale = float(m.group(4))
    except ValueError:
        scale = 0.0
    if w < 1 or h < 1:
        raise ScannerError(f"{path}: the PFM header says the image is {w}x{h}; the file is damaged")
    if not (np.isfinite(scale) and scale != 0):
        raise ScannerError(f"{path}: the PFM scale {m.group(4).decode(errors='replace')!r} is not a non-zero "
                           f"number (its sign gives the byte order); the file is damaged")
    channels = 1 if kind == b"Pf" else 3
    count = w * h * channels
    body = data[m.end():]
    if len(body) < 4 * count:
        raise ScannerError(f"{path} is truncated: {len(body)} bytes of samples for a {w}x{h}x{channels} image "
                           f"({4 * count} needed)")
    with np.errstate(invalid="ignore"):             # a signalling NaN warns when cast; it becomes NaN below
        a = np.frombuffer(body[:4 * count], dtype="<f4" if scale < 0 else ">f4").astype(np.float32)
    a = a.reshape((h, w) if channels == 1 else (h, w, 3))
    a = np.flipud(a).copy()
    a[~np.isfinite(a)] = np.nan
    return a
