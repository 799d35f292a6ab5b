"""``scanner demo``: calibrate and scan an object on the simulated rig, and report its accuracy."""

from __future__ import annotations

import argparse
from pathlib import Path

from calibration.errors import ScannerError
from scanner.commands.args import int_at_least, name_values, positive_float
from scanner.commands.view import add_view_options, live_view

NAME = "demo"
METHODS = ("gray", "phase", "colour", "laser", "active-stereo", "sl-stereo")


def _methods(text: str) -> tuple[str, ...]:
    names = METHODS if text == "all" else tuple(m.strip() for m in text.split(",") if m.strip())
    bad = [m for m in names if m not in METHODS]
    if bad or not names:
        raise argparse.ArgumentTypeError(f"unknown method {', '.join(bad) or text!r}; choose from "
                                         f"{', '.join(METHODS)}, a comma-separated list, or all")
    return tuple(dict.fromkeys(names))


def add_parser(sub) -> argparse.ArgumentParser:
    demo = sub.add_parser("demo", help="calibrate and scan an object on the simulated rig, no hardware needed",
                          description="Calibrate the simulated turntable rig from board images, scan an object "
                                      "through the device interfaces with one or more methods, reconstruct it "
                                      "with the estimated calibration, and report its accuracy against the "
                                      "ground truth.")
    demo.add_argument("--out", required=True, type=Path, help="output folder (created; re-run to resume)")
    demo.add_argument("--object", type=Path, default=None,
                      help="object mesh (PLY, OBJ or STL, in metres); default: a built-in object")
    demo.add_argument("--up", choices=("z", "y"), default="z", help="the mesh's up axis (default z)")
    demo.add_argument("--method", type=_methods, default=("gray",), metavar="M[,M...]|all",
                      help="scan method(s): gray (default), phase, colour, laser, active-stereo, sl-stereo, a list or "
                           "all; several give a comparison table")
    demo.add_argument("--views", type=int_at_least(3), default=None,
                      help="turntable stops (default 16; 180 for the laser)")
    demo.add_argument("--seed", type=int_at_least(0), default=0, help="simulation seed (default 0)")
    demo.add_argument("--camera-width", type=int_at_least(32), default=None,
                      help="simulated camera width in pixels (default 1280; same optics at any width)")
    demo.add_argument("--voxel-mm", type=positive_float, default=None,
                      help="fusion voxel size in mm (default: from the camera's resolution)")
    demo.add_argument("--rig-profile", choices=("ideal", "realistic", "harsh"), default="realistic",
                      help="how hard the simulated rig is: realistic (default: lenses, defocus, a real "
                           "projector's response and latency, sensor patterns, axis wobble, a misprinted "
                           "board), ideal (the estimators' own models) or harsh")
    demo.add_argument("--rig-option", action="append", default=[], metavar="NAME=VALUE",
                      help="change a setting of the simulated rig, e.g. ambient=0.3 or object_colour=patches "
                           "(repeatable)")
    demo.add_argument("--method-option", action="append", default=[], metavar="NAME=VALUE",
                      help="change an option of the scan method, e.g. unwrapping=temporal (repeatable)")
    demo.add_argument("--no-registration", action="store_true",
                      help="trust the turntable's reported angles (skip ICP refinement)")
    demo.add_argument("--no-stream", action="store_true",
                      help="reconstruct each scan after its whole capture instead of station by station during it")
    demo.add_argument("--quick", action="store_true",
                      help="a first look in under a minute: a 320-pixel camera, 8 stops (48 for the laser), a "
                           "shorter calibration session, no second reconstruction with the true calibration; "
                           "--camera-width and --views still apply")
    demo.add_argument("--keep-frames", choices=("decoded", "all", "none"), default="decoded",
                      help="what stays on disk of the frames once used: decoded (default: the range scans, the "
                           "frames that colour them and each calibration view's white frame; enough to resume "
                           "and to reprocess from the range scans), all (to decode again with other options), "
                           "none")
    demo.add_argument("--passes", type=int_at_least(1), default=1,
                      help="turntable passes (default 1); from the second on the simulated operator lays the "
                           "object down, and the passes are registered to each other and fused, underside "
                           "included, without closing the bottom on the platform")
    demo.add_argument("--true-calibration", action="store_true",
                      help="skip the simulated calibration session and scan with the true calibration "
                           "(to compare or debug)")
    demo.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_view_options(demo)
    return demo


def _f(value, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def run(args: argparse.Namespace) -> int:
    from scanner.demo.run import DemoOptions, run_demo
    from scanner.progress.terminal import shown

    if args.views is not None and args.views > 3600:
        raise ScannerError(f"--views must be at most 3600, got {args.views}")
    if args.out.exists() and not args.out.is_dir():
        raise ScannerError(f"--out {args.out} exists and is not a folder; choose another path")
    if args.object is not None and not args.object.exists():
        raise ScannerError(f"object file {args.object} does not exist; give the path of a PLY, OBJ or STL mesh")
    if args.object is not None and args.object.is_file():
        from scanner.io.mesh import read_mesh
        read_mesh(args.object)      # a damaged file is refused here, before the simulator's reader sees it
    if len(args.method) > 1 and args.method_option:
        raise ScannerError("--method-option applies to one method; give a single --method with it")
    options = DemoOptions(out_dir=args.out, object_path=args.object, up=args.up, methods=args.method,
                          views=args.views, seed=args.seed, camera_width=args.camera_width,
                          voxel_m=None if args.voxel_mm is None else args.voxel_mm / 1000.0,
                          rig_options=name_values(args.rig_option, option="--rig-option"),
                          method_options=name_values(args.method_option, option="--method-option"),
                          register=False if args.no_registration else None, true_calibration=args.true_calibration,
                          quick=args.quick, keep_frames=args.keep_frames, passes=args.passes,
                          stream=not args.no_stream, rig_profile=args.rig_profile)
    with live_view(args, args.out), shown(not args.no_progress):
        report = run_demo(options)
        _print_summary(args, report)
    return 0


def _print_summary(args: argparse.Namespace, report: dict) -> None:
    acc = report["accuracy"]
    genus = report.get("genus", {})
    print(f"mesh: {args.out / 'mesh.ply'}  ({report['mesh']['triangles']} triangles, "
          f"watertight: {report['mesh']['watertight']}, genus {genus.get('mesh')} (truth {genus.get('truth')}); "
          f"method {report['method']}, rig profile {report.get('rig_profile')})")
    seen = report.get("observed")
    if seen and seen["accuracy_median_m"] is not None:
        print(f"over the observed surface ({seen['observed_share'] * 100:.1f}% of the object): median "
              f"{seen['accuracy_median_m'] * 1000:.3f} mm ({seen['relative_to_diagonal']['accuracy_median'] * 100:.4f}% "
              f"of the diagonal), completeness {seen['completeness'] * 100:.1f}% within "
              f"{seen['threshold_m'] * 1000:.2f} mm, F-score {seen['f_score']:.3f}")
    synth = report.get("synthesised")
    if synth:
        print(f"synthesised, not measured: {synth['synthesised_area_m2'] * 1e4:.1f} cm2 = "
              f"{synth['synthesised_share'] * 100:.1f}% of the mesh (platform closure "
              f"{synth['platform_closure_share'] * 100:.1f}%, filled holes {synth['filled_share'] * 100:.1f}%)")
    if acc["accuracy_median_m"] is not None:
        print(f"whole mesh vs whole truth: median {acc['accuracy_median_m'] * 1000:.3f} mm "
              f"({acc['relative_to_diagonal']['accuracy_median'] * 100:.4f}% of the diagonal), "
              f"completeness {acc['completeness'] * 100:.1f}% within {acc['threshold_m'] * 1000:.2f} mm, "
              f"F-score {acc['f_score']:.3f}")
    colour = report.get("colour")
    if colour:
        print(f"colour vs the true albedo: median delta E*ab {colour['delta_e_median']:.1f} after one exposure "
              f"gain ({colour['exposure_gain']:.2f}), {colour['delta_e_median_as_stored']:.1f} as stored "
              f"(CIELAB, {colour['vertices']} vertices)")
    true = report.get("observed_true_calibration") or report.get("accuracy_true_calibration")
    if true and true.get("accuracy_median_m"):
        print(f"with the true calibration instead of the estimated one: median "
              f"{true['accuracy_median_m'] * 1000:.3f} mm (estimated/true "
              f"{report['calibration']['accuracy_median_ratio']:.2f})")
    if len(report["comparison"]) > 1:
        print(f"{'method':<8} {'views':>5} {'frames':>6} {'median mm':>9} {'% diag':>7} {'complete':>8} "
              f"{'F':>5} {'watertight':>10} {'capture s':>9}")
        for row in report["comparison"]:
            print(f"{row['method']:<8} {row['views']:>5} {row['frames_per_view']:>6} {_f(row['median_mm'], '.4f'):>9} "
                  f"{_f(row['median_pct_diagonal'], '.4f'):>7} {_f(row['completeness'], '.3f'):>8} "
                  f"{_f(row['f_score'], '.3f'):>5} {row['watertight']!s:>10} {_f(row['capture_s'], '.0f'):>9}")
    print(f"report: {args.out / 'report.json'}  total {report['timings_s']['total']:.1f} s")
    size = sum(p.stat().st_size for p in args.out.rglob("*") if p.is_file())
    print(f"on disk: {size / 1e6:.0f} MB in {args.out} (--keep-frames {args.keep_frames}"
          + ("; 'all' keeps every frame, to decode again)" if args.keep_frames != "all" else ")"))
