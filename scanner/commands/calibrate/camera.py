"""``scanner calibrate camera IMAGES... --board SPEC --out cam.json``: camera intrinsics from board views."""

from __future__ import annotations

import argparse
import glob
from pathlib import Path

from calibration.errors import ScannerError

NAME = "camera"

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")


def expand_images(items: list[str]) -> list[Path]:
    """Image paths from files, folders (their image files, sorted) and glob patterns."""
    out: list[Path] = []
    for item in items:
        p = Path(item)
        if any(ch in item for ch in "*?["):
            found = sorted(Path(m) for m in glob.glob(item))
            if not found:
                raise ScannerError(f"no files match {item!r}; check the pattern (quote it so the shell does not expand it)")
            out.extend(f for f in found if f.is_file())
        elif p.is_dir():
            found = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
            if not found:
                raise ScannerError(f"folder {p} holds no images ({', '.join(IMAGE_SUFFIXES)})")
            out.extend(found)
        elif p.is_file():
            out.append(p)
        else:
            raise ScannerError(f"image {p} does not exist; give image files, a folder or a glob")
    return out


def load_images(items: list[str]) -> list[tuple[str, object]]:
    """``(file name, grey image)`` of every image; an unreadable file is a :class:`ScannerError`."""
    from scanner.io.images import read_image

    images = []
    for path in expand_images(items):
        img = read_image(path, grey=True)
        if img.dtype != "uint8":
            img = (img >> 8).astype("uint8")
        images.append((path.name if path.name not in dict(images) else str(path), img))
    return images


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("camera", help="camera intrinsics from images of a checkerboard or ChArUco board",
                       description="Calibrate a camera (pinhole + OpenCV distortion) from views of a board; "
                                   "prints the RMS, fx fy cx cy with standard deviations and the views left out.")
    p.add_argument("images", nargs="+", help="image files, folders or glob patterns")
    p.add_argument("--board", required=True,
                   help="board spec, e.g. checkerboard:8x6:0.04 or charuco:25x18:0.0075:0.0056:DICT_5X5_1000, "
                        "or a board JSON file")
    p.add_argument("--out", required=True, type=Path, help="rig calibration JSON to write")
    p.add_argument("--calibration", type=Path, default=None,
                   help="existing rig calibration JSON whose camera is replaced (other parts kept)")
    p.add_argument("--dist-coefficients", type=int, choices=(4, 5, 8), default=5,
                   help="distortion coefficients to fit (default 5: k1 k2 p1 p2 k3)")
    p.add_argument("--max-sharpness", type=float, default=None, metavar="PX",
                   help="leave out views whose board edges are wider than PX (10-90%% rise); by default a "
                        "blurred view is kept (its corners get a wider window and its residuals are judged "
                        "against its blur)")
    p.add_argument("--no-blur-check", action="store_true", help=argparse.SUPPRESS)   # the default now
    p.add_argument("--refine-board", action="store_true",
                   help="also estimate the printed board's true shape (not flat, not exactly printed; OpenCV's "
                        "object-releasing calibration); needs views that show every corner")
    return p


def print_camera(label: str, result) -> None:
    cam, std = result.camera, result.std
    k = cam.K
    print(f"{label}: {cam.width}x{cam.height}, RMS {result.rms_px:.3f} px over {len(result.per_view_rms_px)} views")
    print("  " + "  ".join(f"{n} {v:.2f} ± {std.get(n, float('nan')):.2f}"
                           for n, v in (("fx", k[0, 0]), ("fy", k[1, 1]), ("cx", k[0, 2]), ("cy", k[1, 2]))))
    print("  dist " + " ".join(f"{d:.4f}" for d in cam.dist))
    for name, reason in result.rejected.items():
        print(f"  left out {name}: {reason}")
    print(f"  corners cover {result.coverage * 100:.0f}% of the image")
    if getattr(result, "board_points", None) is not None:
        print(f"  the board as estimated is {result.board_flatness_mm():.2f} mm from flat")
    field = getattr(result, "residual_field", None)
    if field is not None:
        print(f"  residual field ({field.grid[0]}x{field.grid[1]} cells): systematic {field.systematic_rms_px:.3f} px "
              f"(noise alone would leave about {field.noise_rms_px:.3f} px)")
    if result.hint:
        print(f"  hint: {result.hint}")


def run(args: argparse.Namespace) -> int:
    from calibration.boards import parse_board
    from calibration.intrinsics import IntrinsicsOptions, calibrate_camera
    from calibration.rig_calibration import RigCalibration

    board = parse_board(args.board)
    base = None if args.calibration is None else RigCalibration.load(args.calibration)
    images = load_images(args.images)
    options = IntrinsicsOptions(dist_coefficients=args.dist_coefficients,
                                max_sharpness_px=None if args.no_blur_check else args.max_sharpness,
                                refine_board=args.refine_board)
    result = calibrate_camera(images, board, options=options)
    if base is None:
        rig = RigCalibration(camera=result.camera, source="estimated")
    else:
        rig = base
        rig.camera = result.camera
        rig.source = "estimated"
    rig.quality["camera"] = {**result.quality(), "board": board.spec}
    rig.save(args.out)
    print_camera("camera", result)
    print(f"wrote {args.out}")
    return 0
