"""Session frame files: lossless in both formats, and bad files named."""

import numpy as np
import pytest

from calibration.errors import ScannerError
from scanner.io.frames import decode_frame, encode_frame, frame_suffix, write_frame


@pytest.mark.parametrize("suffix", [".tif", ".png"])
@pytest.mark.parametrize("image", [
    np.random.default_rng(0).integers(0, 256, (48, 64), dtype=np.uint8),
    np.random.default_rng(1).integers(0, 4096, (48, 64), dtype=np.uint16),
    np.random.default_rng(2).integers(0, 256, (48, 64, 3), dtype=np.uint8),
], ids=["grey8", "grey16", "rgb"])
def test_frames_are_lossless(tmp_path, suffix, image):
    path = tmp_path / f"f{suffix}"
    sha = write_frame(path, image)
    back = decode_frame(path.read_bytes(), path.name)
    assert back.dtype == image.dtype and np.array_equal(back, image)   # RGB stays in R, G, B order
    assert len(sha) == 64 and len(encode_frame(image, suffix)) < image.nbytes * 1.1


def test_bad_frames_are_named(tmp_path):
    with pytest.raises(ScannerError, match="x.tif is not a readable TIFF"):
        decode_frame(b"not a tiff", "x.tif")
    with pytest.raises(ScannerError, match="x.png could not be decoded"):
        decode_frame(b"not a png", "x.png")
    with pytest.raises(ScannerError, match="x.jpg could not be decoded"):      # an imported frame, emptied
        decode_frame(b"", "x.jpg")
    with pytest.raises(ScannerError, match="unknown frame file type"):
        decode_frame(b"", "x.gif")
    with pytest.raises(ScannerError, match="unknown frame format"):
        frame_suffix("jpeg")
