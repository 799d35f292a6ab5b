"""Lossless PNG files, written atomically, and the one colour-to-grey conversion every stage uses."""

from __future__ import annotations

import hashlib
from pathlib import Path

import cv2
import numpy as np

from calibration.atomic_io import atomic_path
from calibration.errors import ScannerError


def write_png(path: Path, image: np.ndarray, *, rgb: bool = False) -> str:
    """Write ``image`` (grey, or RGB if ``rgb``; uint8 or uint16) as PNG; return the file's SHA-256."""
    if rgb and image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise ScannerError(f"could not encode {Path(path).name} as PNG")
    data = buf.tobytes()
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return hashlib.sha256(data).hexdigest()


def to_grey(images: np.ndarray) -> np.ndarray:
    """Grey image(s) from RGB ones ((H, W, 3) or (N, H, W, 3); OpenCV's luma weights); grey ones unchanged."""
    if images.ndim == 4:
        return np.stack([cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in images])
    if images.ndim == 3 and images.shape[2] == 3:
        return cv2.cvtColor(images, cv2.COLOR_RGB2GRAY)
    return images


def read_8bit(path: Path) -> np.ndarray:
    """A stored frame as 8-bit grey or RGB, for showing it (16-bit frames keep their top byte)."""
    if Path(path).suffix.lower() in (".tif", ".tiff"):      # a session's Zstandard TIFF (OpenCV lacks zstd)
        from scanner.io.frames import decode_frame
        try:
            image = decode_frame(Path(path).read_bytes(), Path(path).name)
        except (OSError, ScannerError):
            raise ScannerError(f"cannot read image {path}; check the file") from None
        if image.dtype == np.uint16:
            image = (image >> 8).astype(np.uint8)
        elif image.dtype != np.uint8:
            image = cv2.normalize(image, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
        return image[..., :3] if image.ndim == 3 else image
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ScannerError(f"cannot read image {path}; check the file")
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    elif image.dtype != np.uint8:
        image = cv2.normalize(image, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2RGB if image.shape[2] == 4 else cv2.COLOR_BGR2RGB)
    return image
