"""``scanner merge SCAN... --out MESH.ply``: register range scans from any source and fuse them into one mesh."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from calibration.errors import ScannerError
from scanner.commands.args import positive_float

NAME = "merge"


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("merge", help="register and fuse range scans from any scanner (PLY, sessions)",
                       description="Merge range scans into one mesh: range-grid PLYs (Cyberware, Stanford), "
                                   "PLY meshes or point clouds, this project's range scans (.npz) or session "
                                   "folders. Without --poses the poses are found by global registration; "
                                   "they are then refined by multiway ICP and a pose graph. Writes the mesh, "
                                   "the poses beside it (MESH.poses.json, and MESH.conf for PLY inputs) and a "
                                   "report of every aligned pair (MESH.report.json).")
    p.add_argument("scans", nargs="+", type=Path, metavar="SCAN",
                   help="PLY files, .npz range scans or session folders (their scans/)")
    p.add_argument("--out", required=True, type=Path, help="mesh file to write (PLY)")
    p.add_argument("--poses", type=Path, default=None,
                   help="initial poses: a JSON of 4x4 matrices (list in scan order, or by file name) or a "
                        "Stanford .conf")
    p.add_argument("--voxel", type=positive_float, default=None, metavar="M",
                   help="fusion voxel in metres (default: the scans' sample spacing)")
    p.add_argument("--method", choices=("tsdf", "poisson"), default="tsdf",
                   help="confidence-weighted TSDF (default) or screened Poisson")
    p.add_argument("--no-refine", action="store_true", help="use the initial (or global) poses as they are")
    p.add_argument("--global-voxel", type=positive_float, default=None, metavar="M",
                   help="feature voxel of the global registration (default: 1%% of the largest scan)")
    p.add_argument("--progress", action="store_true", help="progress bars")
    return p


def _inputs(paths: list[Path]):
    from scanner.geometry.range_scan import RangeScan
    from scanner.merge.scan_inputs import ScanInput, load_scan

    out = []
    for path in paths:
        if path.is_dir():
            index = path / "scans" / "index.json"
            if not index.exists():
                raise ScannerError(f"{path} has no range scans (scans/index.json); reconstruct it first "
                                   f"('scanner reconstruct {path}')")
            import numpy as np

            for label in json.loads(index.read_text())["scans"]:
                scan = RangeScan.load(path / "scans" / f"{label}.npz")
                out.append(ScanInput(f"{path.name}/{label}", scan, np.eye(4), "range_scan"))
        else:
            out.append(load_scan(path))
    return out


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from calibration.atomic_io import write_text_atomic
    from scanner import __version__
    from scanner.io.ply import write_ply
    from scanner.io.stanford_conf import write_conf
    from scanner.merge.merge_scans import MergeOptions, merge_scans
    from scanner.merge.scan_inputs import read_initial_poses
    from scanner.registration.global_registration import GlobalOptions

    if args.out.suffix.lower() != ".ply":
        raise ScannerError(f"--out {args.out}: the mesh is written as PLY; give a .ply file")
    inputs = _inputs(args.scans)
    names = [s.name for s in inputs]
    if len(set(names)) != len(names):
        raise ScannerError("two scans have the same file name; poses are reported by name, so rename one")
    poses = read_initial_poses(args.poses, names) if args.poses is not None else None
    options = MergeOptions(voxel_m=args.voxel, method=args.method, refine=not args.no_refine,
                           global_options=GlobalOptions(voxel_m=args.global_voxel))
    result = merge_scans(inputs, initial_poses=poses, options=options, progress=args.progress)
    mesh = result.mesh
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_ply(args.out, mesh.vertices, mesh.triangles, mesh.normals,
              comments=[f"scanner {__version__} merge of {len(inputs) - len(result.left_out)} scans"],
              frame_comment="frame: that of the first merged scan's file")
    stem = args.out.with_suffix("")
    by_name = {n: p for n, p in zip(names, result.world_from_file) if p is not None}
    write_text_atomic(f"{stem}.poses.json", json.dumps(
        {"frame": "world_from_file per scan (the mesh's frame from each file's frame)",
         "poses": {n: np.asarray(p).tolist() for n, p in by_name.items()}, "left_out": result.left_out}, indent=1))
    if any(s.source != "range_scan" for s in inputs):
        write_conf(f"{stem}.conf", by_name)
    write_text_atomic(f"{stem}.report.json", json.dumps(
        {"software": f"scanner {__version__}", "scans": names, "left_out": result.left_out,
         "voxel_m": result.voxel_m, "method": args.method, "timings_s": result.timings_s,
         "mesh": mesh.stats.to_dict(), "pairs": result.pair_report()}, indent=1))
    print(f"mesh: {args.out}  ({len(mesh.triangles)} triangles, watertight: {mesh.stats.watertight}, "
          f"genus {mesh.stats.genus}, Euler characteristic {mesh.stats.euler_characteristic}); "
          f"{len(inputs) - len(result.left_out)} of {len(inputs)} scans merged")
    if result.left_out:
        print(f"left out (overlap no other scan reliably): {', '.join(result.left_out)}")
    print(f"poses: {stem}.poses.json  report: {stem}.report.json  ({result.timings_s['total']:.1f} s)")
    return 0
