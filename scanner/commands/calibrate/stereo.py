"""``scanner calibrate stereo --left IMAGES... --right IMAGES... --board SPEC --out rig.json``."""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "stereo"


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("stereo", help="a stereo pair (two cameras' intrinsics, R, T, E, F) from board image pairs",
                       description="Calibrate two cameras and the pose between them from simultaneous views of a "
                                   "board; pairs are matched by file name, or by order when the names differ.")
    p.add_argument("--left", nargs="+", required=True, help="left camera images, folders or globs")
    p.add_argument("--right", nargs="+", required=True, help="right camera images, folders or globs")
    p.add_argument("--board", required=True, help="board spec or board JSON file (see 'scanner calibrate camera')")
    p.add_argument("--out", required=True, type=Path, help="rig calibration JSON to write")
    p.add_argument("--refine-intrinsics", action="store_true",
                   help="let the stereo fit refine both cameras' intrinsics (default: fixed)")
    return p


def run(args: argparse.Namespace) -> int:
    from calibration.boards import parse_board
    from calibration.stereo import StereoOptions, calibrate_stereo, rectify
    from scanner.commands.calibrate.camera import load_images, print_camera

    board = parse_board(args.board)
    result = calibrate_stereo(load_images(args.left), load_images(args.right), board,
                              options=StereoOptions(refine_intrinsics=args.refine_intrinsics))
    rect = rectify(result)
    rig = result.rig_calibration(rect)
    rig.quality["stereo"]["board"] = board.spec
    rig.save(args.out)
    print_camera("left", result.left)
    print_camera("right", result.right)
    print(f"stereo: RMS {result.rms_px:.3f} px over {len(result.per_pair_rms_px)} pairs, "
          f"baseline {float((result.T ** 2).sum() ** 0.5) * 1000:.2f} mm")
    print(f"  after rectification: vertical disparity RMS {rect.vertical_disparity_rms_px:.3f} px, "
          f"max {rect.vertical_disparity_max_px:.3f} px")
    print(f"wrote {args.out}")
    return 0
