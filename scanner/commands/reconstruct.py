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
    p.add_argument("--from-stage", choices=("scans", "poses", "mesh"), default=None,
                   help="first stage to run; earlier ones are read from the session (default scans, or poses "
                        "when the session's frames were removed by --keep-frames)")
    p.add_argument("--calibration", type=Path, default=None,
                   help="use this rig calibration (JSON, or OpenCV YAML/XML) instead of the session's")
    p.add_argument("--workdir", type=Path, default=None,
                   help="write scans/, poses.json and mesh.ply here instead of into the session "
                        "(keeps a reprocessing apart from the session's own)")
    p.add_argument("--out", type=Path, default=None,
                   help="mesh file, .ply, .stl, .obj or .glb by its extension (default WORKDIR/mesh.ply)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


def run(args: argparse.Namespace) -> int:
    from scanner.io.mesh import mesh_format
    from scanner.progress.terminal import shown
    from scanner.sessions.folder import Session
    from scanner.sessions.reconstruct import default_options, reconstruct_session

    if args.out is not None:
        mesh_format(args.out)       # an unknown extension fails now, not after the reconstruction
    session = Session(args.session)
    from_stage = args.from_stage or ("poses" if session.frames_removed else "scans")
    if args.from_stage is None and from_stage == "poses":
        print(f"{args.session}: its frames were removed after the range scans were made; reconstructing "
              f"from those (--from-stage poses)")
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
                                     from_stage=from_stage, mesh_path=args.out, calibration=calibration,
                                     work_dir=args.workdir)
    out = args.out or (args.workdir or args.session) / "mesh.ply"
    print(f"mesh: {out}  ({len(result.triangles)} triangles, watertight: {result.mesh_stats.watertight}); "
          f"{len(result.scans)} range scans, {sum(s.count for s in result.scans)} points")
    from scanner.sessions.passes import pass_folders, reconstruct_passes

    if pass_folders(session) and args.workdir is None and args.calibration is None and args.from_stage == "scans":
        record = reconstruct_passes(session, first=result, progress=not args.no_progress)
        print(f"passes: {record['mesh']}  ({record['merged']} of {record['passes']} passes merged, "
              f"genus {record['mesh_stats']['genus']})")
    return 0
