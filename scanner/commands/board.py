"""``scanner board SPEC --out board.png --dpi N``: a printable calibration board at true scale."""

from __future__ import annotations

import argparse
from pathlib import Path

from scanner.commands.args import positive_float

NAME = "board"

_INCH_M = 0.0254


def png_with_dpi(image, dpi: float) -> bytes:
    """PNG bytes of a grey image with a pHYs chunk recording ``dpi`` (OpenCV writes none)."""
    import struct
    import zlib

    import cv2

    ok, data = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    data = data.tobytes()
    ppm = round(dpi / _INCH_M)
    body = b"pHYs" + struct.pack(">IIB", ppm, ppm, 1)
    chunk = struct.pack(">I", 9) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)
    ihdr_end = 8 + 8 + 13 + 4  # signature, IHDR length+type, IHDR data, CRC
    return data[:ihdr_end] + chunk + data[ihdr_end:]


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("board", help="write a printable checkerboard or ChArUco board at true scale",
                       description="Write a board image whose PNG records its DPI, so printing it at 100% "
                                   "gives squares of the stated size. Measure a square after printing.")
    p.add_argument("spec", help="board spec, e.g. checkerboard:8x6:0.04 or charuco:25x18:0.0075:0.0056:DICT_5X5_1000")
    p.add_argument("--out", required=True, type=Path, help="PNG file to write")
    p.add_argument("--dpi", type=positive_float, default=300.0, help="printer resolution (default 300)")
    p.add_argument("--margin-mm", type=float, default=10.0, help="white margin around the pattern (default 10)")
    return p


def run(args: argparse.Namespace) -> int:
    from calibration.atomic_io import write_bytes_atomic
    from calibration.boards import parse_board
    from calibration.errors import ScannerError

    board = parse_board(args.spec)
    if args.margin_mm < 0:
        raise ScannerError(f"--margin-mm must not be negative, got {args.margin_mm}")
    if args.out.suffix.lower() != ".png":
        raise ScannerError(f"--out must be a .png file, got {args.out.name}")
    ppm = args.dpi / _INCH_M
    if board.square_m * ppm < 8:
        raise ScannerError(f"at {args.dpi:g} DPI a {board.square_m * 1000:g} mm square is only "
                           f"{board.square_m * ppm:.1f} printer dots; raise --dpi")
    img = board.texture(pixels_per_m=ppm, margin_m=args.margin_mm / 1000.0)
    write_bytes_atomic(args.out, png_with_dpi(img, args.dpi))
    h, w = img.shape
    pw, ph = board.pattern_size_m
    print(f"wrote {args.out}: {w}x{h} px at {args.dpi:g} DPI = {w / ppm * 1000:.1f} x {h / ppm * 1000:.1f} mm "
          f"(pattern {pw * 1000:.1f} x {ph * 1000:.1f} mm); print at 100% scale and check a square is "
          f"{board.square_m * 1000:g} mm")
    return 0
