"""``scanner demo``: scan an object on the simulated rig and report its accuracy."""

from __future__ import annotations

import argparse
from pathlib import Path

from calibration.errors import ScannerError
from scanner.commands.args import int_at_least, name_values, positive_float

NAME = "demo"


def add_parser(sub) -> argparse.ArgumentParser:
    demo = sub.add_parser("demo", help="scan an object on the simulated turntable rig, no hardware needed",
                          description="Scan an object on the simulated camera-projector turntable rig "
                                      "through the device interfaces, reconstruct it, and report its "
                                      "accuracy against the ground truth.")
    demo.add_argument("--out", required=True, type=Path, help="output folder (created; re-run to resume)")
    demo.add_argument("--object", type=Path, default=None,
                      help="object mesh (PLY, OBJ or STL, in metres); default: a built-in object")
    demo.add_argument("--up", choices=("z", "y"), default="z", help="the mesh's up axis (default z)")
    demo.add_argument("--views", type=int_at_least(3), default=16, help="turntable views (default 16, at least 3)")
    demo.add_argument("--seed", type=int_at_least(0), default=0, help="simulation seed (default 0)")
    demo.add_argument("--camera-width", type=int_at_least(32), default=None,
                      help="simulated camera width in pixels (default 1280; same optics at any width)")
    demo.add_argument("--voxel-mm", type=positive_float, default=None,
                      help="fusion voxel size in mm (default: from the camera's resolution)")
    demo.add_argument("--rig-option", action="append", default=[], metavar="NAME=VALUE",
                      help="change a setting of the simulated rig, e.g. backlash_deg=0.5 (repeatable)")
    demo.add_argument("--no-registration", action="store_true",
                      help="trust the turntable's reported angles (skip ICP refinement)")
    demo.add_argument("--true-calibration", action="store_true",
                      help="skip the simulated calibration session and scan with the true calibration "
                           "(by default the rig is calibrated from board images first, in OUT/calibration)")
    return demo


def run(args: argparse.Namespace) -> int:
    from scanner.demo import DemoOptions, run_demo

    if args.views > 720:
        raise ScannerError(f"--views must be at most 720, got {args.views}")
    if args.out.exists() and not args.out.is_dir():
        raise ScannerError(f"--out {args.out} exists and is not a folder; choose another path")
    if args.object is not None and not args.object.exists():
        raise ScannerError(f"object file {args.object} does not exist; give the path of a PLY, OBJ or STL mesh")
    report = run_demo(DemoOptions(out_dir=args.out, object_path=args.object, up=args.up, views=args.views,
                                  seed=args.seed, camera_width=args.camera_width,
                                  voxel_m=None if args.voxel_mm is None else args.voxel_mm / 1000.0,
                                  rig_options=name_values(args.rig_option, option="--rig-option"),
                                  register=not args.no_registration, true_calibration=args.true_calibration))
    acc = report["accuracy"]
    print(f"mesh: {args.out / 'mesh.ply'}  ({report['mesh']['triangles']} triangles, "
          f"watertight: {report['mesh']['watertight']})")
    if acc["accuracy_median_m"] is not None:
        print(f"accuracy vs ground truth: median {acc['accuracy_median_m'] * 1000:.3f} mm "
              f"({acc['relative_to_diagonal']['accuracy_median'] * 100:.3f}% of the diagonal), "
              f"completeness {acc['completeness'] * 100:.1f}% within {acc['threshold_m'] * 1000:.2f} mm, "
              f"F-score {acc['f_score']:.3f}")
    true = report.get("accuracy_true_calibration")
    if true and true.get("accuracy_median_m") is not None and acc["accuracy_median_m"] is not None:
        print(f"calibration: estimated (scan above); with the true calibration the median would be "
              f"{true['accuracy_median_m'] * 1000:.3f} mm (ratio "
              f"{acc['accuracy_median_m'] / true['accuracy_median_m']:.3f})")
    print(f"report: {args.out / 'report.json'}  total {report['timings_s']['total']:.1f} s")
    return 0
