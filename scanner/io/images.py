"""Lossless PNG files, written atomically, and the one colour-to-grey conversion every stage uses."""

from __future__ import annotations

import hashlib
import zlib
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


#: Deflate packs at most ~1032 bytes into one; a PNG whose header claims more pixels than that is a bomb.
_DEFLATE_MAX_RATIO = 1100
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _png_declared_bytes(data: bytes) -> int | None:
    """The decoded size a PNG's IHDR declares (width x height x 8 bytes at most per pixel), or None."""
    if data[:8] != _PNG_MAGIC or len(data) < 24 or data[12:16] != b"IHDR":
        return None
    return int.from_bytes(data[16:20], "big") * int.from_bytes(data[20:24], "big") * 8


_PNG_CHANNELS = {0: 1, 2: 3, 3: 1, 4: 2, 6: 4}


def png_problem(data: bytes, *, decompress: bool = True) -> str | None:
    """What is wrong with a PNG file's structure (chunk checksums, the compressed data, a row's filter),
    or None; checked here because libpng, inside OpenCV, prints its complaints about a damaged file
    straight to the process's stderr (an extra line under the command line's one-line error).

    The chunk checksums cost ~1 ms a megabyte; ``decompress`` (about half a decode's time) also
    inflates the data and checks its length and row filters.
    """
    if data[:8] != _PNG_MAGIC:
        return None
    pos, idat, header = 8, [], None
    while pos + 12 <= len(data):
        length = int.from_bytes(data[pos:pos + 4], "big")
        kind = data[pos + 4:pos + 8]
        body = data[pos + 8:pos + 8 + length]
        if len(body) != length or pos + 12 + length > len(data):
            return f"its {kind.decode('latin-1')!r} chunk is cut short"
        if zlib.crc32(kind + body) != int.from_bytes(data[pos + 8 + length:pos + 12 + length], "big"):
            return f"its {kind.decode('latin-1')!r} chunk fails its checksum"
        if kind == b"IHDR":
            header = body
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
        pos += 12 + length
    else:
        return "it ends before its IEND chunk"
    if header is None or len(header) != 13 or not idat:
        return "it has no image header or no image data"
    if not decompress:
        return None
    width, height = int.from_bytes(header[:4], "big"), int.from_bytes(header[4:8], "big")
    depth, colour, interlace = header[8], header[9], header[12]
    if colour not in _PNG_CHANNELS or depth not in (1, 2, 4, 8, 16) or width == 0 or height == 0:
        return "its header is not one of a PNG image"
    try:
        raw = zlib.decompress(b"".join(idat))
    except zlib.error as e:
        return f"its compressed image data is damaged ({e})"
    if interlace == 0:
        row = (width * _PNG_CHANNELS[colour] * depth + 7) // 8 + 1
        if len(raw) != row * height:
            return f"it holds {len(raw)} bytes of image data, not the {row * height} its header says"
        if np.frombuffer(raw, np.uint8)[::row].max(initial=0) > 4:
            return "a row has an unknown filter"
    return None


def read_image(path: str | Path, *, grey: bool = False, what: str = "image") -> np.ndarray:
    """An image file a user hands in (PNG, TIFF, JPEG, PPM, ...) as uint8 or uint16, grey (H, W) or RGB (H, W, 3).

    The one reader of users' pictures: a missing file, a folder, a file that is not an image or
    is damaged, a PNG whose header declares more pixels than its size can hold (a decompression
    bomb), 2-channel or float images are each a :class:`ScannerError` naming the file. An alpha
    channel is dropped; ``grey`` converts colour to grey (:func:`to_grey`).
    """
    path = Path(path)
    if not path.is_file():
        raise ScannerError(f"cannot read {what} {path}: {'it is a folder' if path.is_dir() else 'it does not exist'}; "
                           f"check the path")
    try:
        data = path.read_bytes()
    except OSError as e:
        raise ScannerError(f"cannot read {what} {path}: {e.strerror or e}") from None
    declared = _png_declared_bytes(data)
    if declared is not None and declared > _DEFLATE_MAX_RATIO * len(data) + 2**20:
        raise ScannerError(f"cannot read {what} {path}: its PNG header declares {declared // 8} pixels, more "
                           f"than {len(data)} bytes can hold; the file is damaged")
    problem = png_problem(data)
    if problem:
        raise ScannerError(f"cannot read {what} {path}: a damaged PNG file ({problem}); check the file")
    rgb = False
    if path.suffix.lower() in (".tif", ".tiff") and data:   # a session's frames are Zstandard TIFF (not OpenCV's)
        from scanner.io.frames import decode_frame
        try:
            image, rgb = decode_frame(data, path.name), True
        except ScannerError as e:
            raise ScannerError(f"cannot read {what} {path}: {e}; check the file") from None
    else:
        try:
            image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) if data else None
        except cv2.error:
            image = None
    if image is None or image.size == 0:
        raise ScannerError(f"cannot read {what} {path}: not an image file OpenCV reads (PNG, TIFF, JPEG, PPM, PGM, "
                           f"...) or damaged; check the file")
    if image.dtype not in (np.uint8, np.uint16):
        raise ScannerError(f"cannot read {what} {path}: it holds {image.dtype} samples; give an 8- or 16-bit image")
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[..., 0]
    if image.ndim == 3:
        if image.shape[2] not in (3, 4):
            raise ScannerError(f"cannot read {what} {path}: it has {image.shape[2]} channels; give a grey, RGB or "
                               f"RGBA image")
        image = image[..., :3] if rgb else cv2.cvtColor(image, cv2.COLOR_BGRA2RGB if image.shape[2] == 4
                                                        else cv2.COLOR_BGR2RGB)
    return to_grey(image) if grey else image
