"""``scanner calibrate turntable FOLDER --board SPEC --calibration cam.json --out rig.json``: the turntable axis."""

from __future__ import annotations

import argparse
from pathlib import Path

from calibration.errors import ScannerError

NAME = "turntable"

_LAYOUT = """\
FOLDER layout (as `scanner demo` and scanner.rig_calibration.session write it):
  FOLDER/turntable/frames/view_NNN/  the board standing on the platform, facing the camera, at
                                     one turntable angle each (3 or more, spanning 30 deg or
                                     more, e.g. -60..60): an image NNN_white.png and a view.json
                                     with "angle_deg" (the turntable's reported angle) and its
                                     "frames" (scanner.rig_calibration.view_capture layout)
  FOLDER/platform/frames/view_000/   optional: the board lying flat on the platform, print up
                                     (gives the platform surface; else the lowest corner seen)"""


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("turntable", help="turntable axis and platform from board views at several angles",
                       description="Fit the turntable's rotation axis (direction and a point, camera frame) "
                                   "and the platform plane from a board on the platform seen at several "
                                   "angles; writes camera_from_base into the rig calibration.",
                       epilog=_LAYOUT, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folder", type=Path, help="calibration folder (see the layout below)")
    p.add_argument("--board", required=True, help="board spec, e.g. checkerboard:9x7:0.025, or a board JSON file")
    p.add_argument("--calibration", required=True, type=Path, help="rig calibration JSON with the camera")
    p.add_argument("--out", required=True, type=Path, help="rig calibration JSON to write")
    p.add_argument("--board-thickness-mm", type=float, default=0.0,
                   help="thickness of the board lying flat (its print is this far above the platform)")
    return p


def run(args: argparse.Namespace) -> int:
    from calibration.boards import parse_board
    from calibration.rig_calibration import RigCalibration
    from scanner.rig_calibration.from_frames import fit_turntable_from_folders

    if not (args.folder / "turntable").is_dir():
        raise ScannerError(f"{args.folder} has no turntable/ folder; see `scanner calibrate turntable --help`")
    if args.board_thickness_mm < 0:
        raise ScannerError(f"--board-thickness-mm must not be negative, got {args.board_thickness_mm}")
    board = parse_board(args.board)
    rig = RigCalibration.load(args.calibration)
    platform = args.folder / "platform"
    res = fit_turntable_from_folders(args.folder / "turntable", platform if platform.is_dir() else None, board,
                                     rig.camera, board_thickness_m=args.board_thickness_mm / 1000.0)
    rig.camera_from_base = res.camera_from_base
    rig.quality["turntable"] = {**res.quality(), "board": board.spec}
    rig.save(args.out)
    d, c = res.direction, res.point * 1000
    print(f"turntable axis (camera frame): direction {d[0]:+.5f} {d[1]:+.5f} {d[2]:+.5f}, "
          f"point {c[0]:.2f} {c[1]:.2f} {c[2]:.2f} mm")
    print(f"  residuals: RMS {res.residual_rms_mm:.3f} mm, max {res.residual_max_mm:.3f} mm over "
          f"{len(res.fitted_angles_deg)} angles")
    for name in res.fitted_angles_deg:
        print(f"  {name}: fitted {res.fitted_angles_deg[name]:+.3f} deg, reported {res.reported_angles_deg[name]:+.3f}")
    if res.platform_normal_angle_deg is not None:
        print(f"  platform normal vs axis: {res.platform_normal_angle_deg:.3f} deg")
    print(f"wrote {args.out}")
    return 0
