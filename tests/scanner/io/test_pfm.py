"""PFM files: Middlebury's layout (rows bottom to top, inf unknown, the scale's sign the byte order),
checked byte by byte and against OpenCV's independent PFM reader and writer."""

import cv2
import numpy as np
import pytest

from calibration.errors import ScannerError
from scanner.io.pfm import read_pfm, write_pfm


def _image():
    a = np.arange(12, dtype=np.float32).reshape(3, 4) * 1.5 - 2.0
    a[1, 2] = np.nan
    return a


def test_the_file_layout_is_middleburys(tmp_path):
    a = _image()
    write_pfm(tmp_path / "a.pfm", a)
    data = (tmp_path / "a.pfm").read_bytes()
    assert data.startswith(b"Pf\n4 3\n-1.0\n")
    body = np.frombuffer(data[len(b"Pf\n4 3\n-1.0\n"):], "<f4").reshape(3, 4)
    assert np.array_equal(body[0], a[2]) and np.array_equal(body[2], a[0]), "rows are stored bottom to top"
    assert np.isinf(body[1, 2]), "unknown is written as inf"


def test_round_trip_and_big_endian(tmp_path):
    a = _image()
    for little in (True, False):
        write_pfm(tmp_path / "b.pfm", a, little_endian=little)
        b = read_pfm(tmp_path / "b.pfm")
        assert b.dtype == np.float32 and np.array_equal(np.isnan(b), np.isnan(a))
        assert np.array_equal(b[np.isfinite(a)], a[np.isfinite(a)])
    assert (tmp_path / "b.pfm").read_bytes().split(b"\n")[2] == b"1.0"


def test_opencv_reads_what_we_write_and_we_read_what_opencv_writes(tmp_path):
    a = _image()
    write_pfm(tmp_path / "ours.pfm", a)
    theirs = cv2.imread(str(tmp_path / "ours.pfm"), cv2.IMREAD_UNCHANGED)
    assert theirs.shape == a.shape and np.isinf(theirs[1, 2])
    assert np.array_equal(theirs[np.isfinite(a)], a[np.isfinite(a)])
    assert cv2.imwrite(str(tmp_path / "cv.pfm"), np.where(np.isnan(a), np.inf, a).astype(np.float32))
    back = read_pfm(tmp_path / "cv.pfm")
    assert np.isnan(back[1, 2]) and np.array_equal(back[np.isfinite(a)], a[np.isfinite(a)])
    colour = np.dstack([a, a + 1, a + 2])
    write_pfm(tmp_path / "rgb.pfm", colour)
    assert read_pfm(tmp_path / "rgb.pfm").shape == (3, 4, 3)


def test_bad_files_are_clear_errors(tmp_path):
    (tmp_path / "x.pfm").write_bytes(b"P6\n1 1\n255\n\x00\x00\x00")
    with pytest.raises(ScannerError, match="not a PFM"):
        read_pfm(tmp_path / "x.pfm")
    (tmp_path / "t.pfm").write_bytes(b"Pf\n4 3\n-1\n" + b"\x00" * 8)
    with pytest.raises(ScannerError, match="truncated"):
        read_pfm(tmp_path / "t.pfm")
    with pytest.raises(ScannerError, match="cannot read"):
        read_pfm(tmp_path / "missing.pfm")
