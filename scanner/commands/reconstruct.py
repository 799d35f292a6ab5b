"""``scanner reconstruct SESSION``: reprocess a captured session offline, from any stage."""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

from scanner.commands.args import name_values, positive_float

NAME = "reconstruct"


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("reconstruct", help="reconstruct a captured session offline (no hardware)",
                       description="Turn a session's frames into range scans (scans/), refine their poses "
                                   "(poses.json) and fuse them into a mesh (mesh.ply); rerun any stage with "
                                   "other options.")
    p.add_argument("session", type=Path, help="session folder written by 'scanner scan'")
    p.add_argument("--method-option", action="append", default=[], metavar="NAME=VALUE",
                   help="change an option of the session's scan method, e.g. subpixel=false (repeatable)")
    p.add_argument("--voxel-mm", type=positive_float, default=None,
                   help="fusion voxel size in mm (default: from the camera's resolution)")
    p.add_argument("--no-registration", action="store_true", help="trust the turntable's reported angles")
    p.add_argument("--from-stage", choices=("scans", "poses", "mesh"), default="scans",
                   help="first stage to run; earlier ones are read from the session (default scans)")
    p.add_argument("--calibration", type=Path, default=None,
                   help="use this rig calibration (JSON, or OpenCV YAML/XML) instead of the session's")
    p.add_argument("--workdir", type=Path, default=None,
                   help="write scans/, poses.json and mesh.ply here instead of into the session "
                        "(keeps a reprocessing apart from the session's own)")
    p.add_argument("--out", type=Path, default=None, help="mesh file (default WORKDIR/mesh.ply)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


def run(args: argparse.Namespace) -> int:
    from scanner.progress.terminal import shown
    from scanner.sessions.folder import Session
    from scanner.sessions.reconstruct import default_options, reconstruct_session

    session = Session(args.session)
    calibration = None
    if args.calibration is not None:
        if args.calibration.suffix.lower() in (".yaml", ".yml", ".xml"):
            from calibration.opencv_storage import read_opencv
            calibration = read_opencv(args.calibration)
        else:
            from calibration.rig_calibration import RigCalibration
            calibration = RigCalibration.load(args.calibration)
    options = default_options(session, register_views=not args.no_registration)
    if args.voxel_mm is not None:
        options = replace(options, voxel_m=args.voxel_mm / 1000.0)
    with shown(not args.no_progress):
        result = reconstruct_session(session, options=options,
                                     method_options=name_values(args.method_option, option="--method-option"),
                                     from_stage=args.from_stage, mesh_path=args.out, calibration=calibration,
                                     work_dir=args.workdir)
    out = args.out or (args.workdir or args.session) / "mesh.ply"
    print(f"mesh: {out}  ({len(result.triangles)} triangles, watertight: {result.mesh_stats.watertight}); "
          f"{len(result.scans)} range scans, {sum(s.count for s in result.scans)} points")
    return 0
