"""A scan session's frame files: lossless, fast to read back, written atomically with a checksum.

Two formats, by file suffix:

``.tif`` (``"tiff-zstd"``, new sessions' default)
    TIFF, one strip per frame compressed with Zstandard at level 1
    (tifffile and imagecodecs): grey, RGB, 8 or 16 bits.
``.png`` (``"png"``, the format of sessions made before; still read and, for them, written)
    PNG at zlib level 1 (OpenCV).

Chosen by measurement (``benchmarks/pipeline.py``, key ``frame_formats``): on
the demo's 1280x1024 8-bit frames, PNG at level 1 took about 13-17 ms a frame to
read and 750 kB; TIFF with Zstandard at level 1 about 3-5 ms and 710 kB (the
sensor noise leaves little for any lossless coder); uncompressed TIFF reads in
under 1 ms but takes 1.31 MB, and its checksum then costs more than the
decompression saved. PNG at level 0 (stored) reads in about 5 ms at 1.31 MB;
TIFF with LZW or Deflate are as slow as PNG. Zstandard-compressed TIFF
(compression tag 50000) is read by tifffile and libtiff 4.0.10 or newer.

A session made by ``scanner import`` keeps the other scanner's frames byte for byte, in
their own format (``.jpg``, ``.bmp``, ...: :data:`IMPORTED_SUFFIXES`): those are read here,
never written.
"""

from __future__ import annotations

import hashlib
import io
from pathlib import Path

import cv2
import numpy as np
import tifffile

from calibration.atomic_io import atomic_path
from calibration.errors import ScannerError

#: Format name -> file suffix.
FRAME_FORMATS = {"tiff-zstd": ".tif", "png": ".png"}
#: What new sessions store.
DEFAULT_FRAME_FORMAT = "tiff-zstd"
_ZSTD_LEVEL = 1
#: Formats of frames copied from another scanner's capture (read with OpenCV, never written).
IMPORTED_SUFFIXES = (".jpg", ".jpeg", ".bmp")
#: The largest frame a TIFF header may declare before it is believed (a 16-bit RGB 12k x 8k frame).
MAX_FRAME_BYTES = 12_000 * 8_000 * 3 * 2


def frame_suffix(frame_format: str) -> str:
    """The file suffix of ``frame_format``."""
    try:
        return FRAME_FORMATS[frame_format]
    except KeyError:
        raise ScannerError(f"unknown frame format {frame_format!r}; known: {', '.join(FRAME_FORMATS)}") from None


def encode_frame(image: np.ndarray, suffix: str) -> bytes:
    """The file contents of ``image`` (grey (H, W) or RGB (H, W, 3); uint8 or uint16) for ``suffix``."""
    if suffix == ".png":
        if image.ndim == 3:
            image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
        ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
        if not ok:
            raise ScannerError(f"could not encode a {image.dtype} {image.shape} frame as PNG")
        return buf.tobytes()
    if suffix in (".tif", ".tiff"):
        out = io.BytesIO()
        tifffile.imwrite(out, image, photometric="rgb" if image.ndim == 3 else "minisblack",
                         compression="zstd", compressionargs={"level": _ZSTD_LEVEL},
                         rowsperstrip=image.shape[0], metadata=None)
        return out.getvalue()
    raise ScannerError(f"frames cannot be stored as {suffix!r}; use one of {', '.join(FRAME_FORMATS.values())}")


def write_frame(path: Path, image: np.ndarray) -> str:
    """Write ``image`` in the format of ``path``'s suffix, atomically; return the file's SHA-256."""
    data = encode_frame(image, Path(path).suffix.lower())
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return hashlib.sha256(data).hexdigest()


def decode_frame(data: bytes, name: str) -> np.ndarray:
    """The image in file contents ``data`` of frame file ``name`` (RGB order for colour frames)."""
    suffix = Path(name).suffix.lower()
    if suffix == ".png":
        from scanner.io.images import png_problem
        problem = png_problem(data, decompress=False)      # libpng would print its complaint to stderr
        if problem:
            raise ScannerError(f"frame {name} is a damaged PNG file: {problem}")
    if suffix == ".png" or suffix in IMPORTED_SUFFIXES:
        try:
            img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data else None
        except cv2.error:
            img = None
        if img is not None and img.ndim == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    elif suffix in (".tif", ".tiff"):
        try:
            with tifffile.TiffFile(io.BytesIO(data)) as tif:
                page = tif.pages[0]
                if int(np.prod(page.shape)) * page.dtype.itemsize > MAX_FRAME_BYTES:
                    raise ScannerError(f"frame {name} declares a {page.shape} image, larger than any camera's")
                img = page.asarray(maxworkers=1)
        except ScannerError:
            raise
        except Exception as e:      # tifffile and imagecodecs raise many types for damaged data
            raise ScannerError(f"frame {name} is not a readable TIFF ({type(e).__name__}: {e})") from None
    else:
        raise ScannerError(f"frame {name}: unknown frame file type {suffix!r}")
    if img is None:
        raise ScannerError(f"frame {name} could not be decoded")
    return img
