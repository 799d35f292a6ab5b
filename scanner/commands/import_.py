"""``scanner import FOLDER --out SESSION``: another scanner's capture as a session (then ``scanner reconstruct``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from scanner.commands.args import name_values

NAME = "import"

_EPILOG = """\
formats:
  desktop-turntable   a webcam, one line laser and a stepper turntable (github srv/desktop_3d_scanner):
                      scan_frames/step_numK.jpg, camera_calib_images/, laser_calib_images/,
                      table_frames/step_num_tableK.jpg (the platform's ArUco markers) [, TableCalib.jpg]
                      options: board=checkerboard:8x6:0.04 step_deg=360/N direction=auto|ccw|cw
                      laser_colour=green marker_dictionary=DICT_4X4_50 marker_size_mm=30
                      marker_scale=laser|nominal working_radius_mm=100 working_height_mm=200 sectors=16
                      overlap=1 max_edge_factor=6 (the laser method's options for one laser)
                      board_views=N laser_views=N (use at most N calibration images)

The camera, the laser plane and the turntable axis are estimated from the capture's own
calibration images; the frames are copied unchanged, with checksums; the source is only read.
Run the same command again to finish an interrupted import."""


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("import", help="turn another scanner's frames and calibration images into a session",
                       description="Import a capture made by another scanner: calibrate its rig from its "
                                   "calibration images and write its frames as a scan session, which "
                                   "'scanner reconstruct SESSION' turns into a mesh.",
                       epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folder", type=Path, help="the capture's folder (read only)")
    p.add_argument("--out", required=True, type=Path, help="session folder to write")
    p.add_argument("--format", default=None, help="the capture's layout (default: recognised from the folder)")
    p.add_argument("--option", action="append", default=[], metavar="NAME=VALUE",
                   help="an option of the format's importer (repeatable; see below)")
    p.add_argument("--calibration", type=Path, default=None,
                   help="use this rig calibration JSON instead of calibrating from the capture's images")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def run(args: argparse.Namespace) -> int:
    from calibration.rig_calibration import RigCalibration
    from scanner.importers import import_capture
    from scanner.importers.base import suggested_voxel_mm
    from scanner.progress.terminal import shown

    calibration = RigCalibration.load(args.calibration) if args.calibration is not None else None
    with shown(not args.no_progress):
        result = import_capture(args.folder, args.out, format=args.format,
                                options=name_values(args.option, option="--option"), calibration=calibration,
                                progress=not args.no_progress)
    session, q = result.session, result.session.calibration.quality
    cam = q.get("camera", {})
    print(f"imported {len(session.stations)} stations ({result.format}) into {session.path} "
          f"in {result.seconds:.0f} s")
    if result.calibrated:
        k = session.calibration.camera.K
        print(f"  camera: RMS {cam.get('rms_px', float('nan')):.3f} px over {cam.get('views_used')} views; "
              f"fx {k[0, 0]:.2f} fy {k[1, 1]:.2f} cx {k[0, 2]:.2f} cy {k[1, 2]:.2f}")
        for i, las in enumerate(q.get("laser", [])):
            print(f"  laser {i}: plane RMS {las['residual_mm']:.3f} mm, {las['inliers']} points from "
                  f"{las['views']} views")
        tt = q.get("turntable", {})
        print(f"  turntable axis from {tt.get('views_used')} marker views: residual RMS "
              f"{tt.get('residual_rms_mm', float('nan')):.3f} mm, turns {tt.get('sense')}; markers "
              f"{tt.get('marker_size_mm')} mm (nominal {tt.get('nominal_marker_size_mm')} mm; size from: "
              f"{tt.get('marker_scale')})")
        half = tt.get("check_on_scan_frames", {}).get("half_turn", {})
        if half.get("median_mm") is not None:
            print(f"  checked on the scan frames' markers: corners half a turn apart agree to "
                  f"{half['median_mm']:.2f} mm (median), {half['p90_mm']:.2f} mm (90th percentile)")
    voxel_mm = suggested_voxel_mm(session.calibration)
    print(f"reconstruct it with: scanner reconstruct {session.path}  (voxel {voxel_mm:g} mm: 1.5 camera pixels "
          f"at the axis, the session's default; thin parts need it)")
    return 0
