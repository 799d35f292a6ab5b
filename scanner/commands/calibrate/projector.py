"""``scanner calibrate projector FOLDER --board SPEC --out rig.json``: projector from Gray-code board poses."""

from __future__ import annotations

import argparse
from pathlib import Path

from calibration.errors import ScannerError
from scanner.commands.args import image_size

NAME = "projector"

_LAYOUT = """\
FOLDER layout (as `scanner demo` and scanner.rig_calibration.session write it):
  FOLDER/poses/frames/view_NNN/   one board pose each: the Gray-code sequence for the
                                  projector (white, black, then column and row bits each with
                                  its inverse, most significant first), files NNN_<pattern>.png
                                  and a view.json listing them (scanner.rig_calibration.view_capture layout)
  FOLDER/response/                optional: level_LLL.png (uniform grey LLL), exposure_*.png
                                  and response.json, for the projector's response (gamma)
The camera is calibrated from the poses' white frames unless --calibration gives one."""


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("projector", help="projector intrinsics and camera-projector pose from Gray-code board poses",
                       description="Calibrate a projector as an inverse camera: board corners carried into "
                                   "projector coordinates through local homographies of the decoded Gray code "
                                   "(Moreno & Taubin 2012), then OpenCV calibration and stereo calibration.",
                       epilog=_LAYOUT, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folder", type=Path, help="calibration folder (see the layout below)")
    p.add_argument("--board", required=True, help="board spec, e.g. checkerboard:9x7:0.025, or a board JSON file")
    p.add_argument("--projector-size", required=True, type=image_size, metavar="WIDTHxHEIGHT", help="projector resolution, e.g. 1024x768")
    p.add_argument("--calibration", type=Path, default=None,
                   help="rig calibration JSON to update (its camera is kept as the starting point)")
    p.add_argument("--out", required=True, type=Path, help="rig calibration JSON to write")
    p.add_argument("--fix-intrinsics", action="store_true",
                   help="keep camera and projector intrinsics fixed in the stereo step")
    return p


def run(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from calibration.boards import parse_board
    from calibration.projector_calibration import ProjectorCalibrationOptions
    from calibration.rig_calibration import RigCalibration
    from scanner.rig_calibration.from_frames import (
        calibrate_camera_from_poses,
        calibrate_projector_from_poses,
        fit_response_from_folder,
    )

    if not (args.folder / "poses").is_dir():
        raise ScannerError(f"{args.folder} has no poses/ folder; see `scanner calibrate projector --help` for the layout")
    board = parse_board(args.board)
    size = args.projector_size
    cam = calibrate_camera_from_poses(args.folder / "poses", board)
    base = None if args.calibration is None else RigCalibration.load(args.calibration)
    if base is not None:
        if base.camera.shape != cam.camera.shape:
            raise ScannerError(f"--calibration's camera is {base.camera.width}x{base.camera.height} but the frames are "
                               f"{cam.camera.width}x{cam.camera.height}; use the calibration of this camera mode")
        cam = replace(cam, camera=base.camera)
    options = ProjectorCalibrationOptions(refine_intrinsics=not args.fix_intrinsics)
    res = calibrate_projector_from_poses(args.folder / "poses", board, cam, size, options=options)
    rig = base or RigCalibration(camera=res.camera, source="estimated")
    rig.camera, rig.projector, rig.camera_from_projector = res.camera, res.projector, res.camera_from_projector
    rig.source = "estimated"
    rig.quality["camera"] = {**cam.quality(), "board": board.spec}
    rig.quality["projector"] = {**res.quality(), "board": board.spec}
    if (args.folder / "response" / "response.json").exists():
        response, camera_gamma = fit_response_from_folder(args.folder / "response")
        rig.projector_gamma, rig.projector_response = response.gamma, response.response
        rig.quality["projector_response"] = {**response.quality(), "camera_gamma": camera_gamma}
    rig.save(args.out)
    k = res.projector.K
    print(f"projector: {size[0]}x{size[1]}, RMS {res.projector_rms_px:.3f} px, stereo RMS {res.stereo_rms_px:.3f} px "
          f"over {len(res.per_view_rms_px)} poses")
    print(f"  fx {k[0, 0]:.2f}  fy {k[1, 1]:.2f}  cx {k[0, 2]:.2f}  cy {k[1, 2]:.2f}  "
          f"baseline {res.quality()['baseline_mm']:.1f} mm")
    for name, reason in res.rejected.items():
        print(f"  left out {name}: {reason}")
    if rig.projector_gamma is not None:
        print(f"  gamma {rig.projector_gamma:.3f}")
    print(f"wrote {args.out}")
    return 0
