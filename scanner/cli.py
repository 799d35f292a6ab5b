"""The ``scanner`` command line.

Errors a user can fix (:class:`calibration.ScannerError`, bad options) are
printed as one line, ``scanner: error: ...``, with exit status 2; an interrupt
exits with 130 and says how to resume. Everything below this module logs
instead of printing.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from calibration.errors import ScannerError

log = logging.getLogger("scanner")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, no usage dump
        self.exit(2, f"scanner: error: {message} (see 'scanner {self.prog.split()[-1]} --help')\n"
                  if " " in self.prog else f"scanner: error: {message} (see 'scanner --help')\n")


def _int_at_least(minimum: int):
    """An argparse type: a whole number not below ``minimum``."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {v}")
        return v
    return parse


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return v


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="scanner", description="Active-sensor 3D scanning, from capture to a metric PLY.")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    demo = sub.add_parser("demo", help="scan an object on the simulated turntable rig, no hardware needed",
                          description="Scan an object on the simulated camera-projector turntable rig "
                                      "through the device interfaces, reconstruct it, and report its "
                                      "accuracy against the ground truth.")
    demo.add_argument("--out", required=True, type=Path, help="output folder (created; re-run to resume)")
    demo.add_argument("--object", type=Path, default=None,
                      help="object mesh (PLY, OBJ or STL, in metres); default: a built-in object")
    demo.add_argument("--up", choices=("z", "y"), default="z", help="the mesh's up axis (default z)")
    demo.add_argument("--views", type=_int_at_least(3), default=16, help="turntable views (default 16, at least 3)")
    demo.add_argument("--seed", type=_int_at_least(0), default=0, help="simulation seed (default 0)")
    demo.add_argument("--camera-width", type=_int_at_least(32), default=None,
                      help="simulated camera width in pixels (default 1280; same optics at any width)")
    demo.add_argument("--voxel-mm", type=_positive_float, default=None,
                      help="fusion voxel size in mm (default: from the camera's resolution)")
    demo.add_argument("--rig-option", action="append", default=[], metavar="NAME=VALUE",
                      help="change a setting of the simulated rig, e.g. backlash_deg=0.5 (repeatable)")
    demo.add_argument("--no-registration", action="store_true",
                      help="trust the turntable's reported angles (skip ICP refinement)")
    return parser


def _rig_options(items: list[str]) -> dict:
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise ScannerError(f"--rig-option expects NAME=VALUE, got {item!r}")
        out[name.strip()] = value.strip()
    return out


def _setup_logging(verbosity: int) -> None:
    level = logging.WARNING if verbosity == 0 else logging.INFO if verbosity == 1 else logging.DEBUG
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)


def _run_demo(args: argparse.Namespace) -> int:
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
                                  rig_options=_rig_options(args.rig_option),
                                  register=not args.no_registration))
    acc = report["accuracy"]
    print(f"mesh: {args.out / 'mesh.ply'}  ({report['mesh']['triangles']} triangles, "
          f"watertight: {report['mesh']['watertight']})")
    if acc["accuracy_median_m"] is not None:
        print(f"accuracy vs ground truth: median {acc['accuracy_median_m'] * 1000:.3f} mm "
              f"({acc['relative_to_diagonal']['accuracy_median'] * 100:.3f}% of the diagonal), "
              f"completeness {acc['completeness'] * 100:.1f}% within {acc['threshold_m'] * 1000:.2f} mm, "
              f"F-score {acc['f_score']:.3f}")
    print(f"report: {args.out / 'report.json'}  total {report['timings_s']['total']:.1f} s")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    _setup_logging(args.verbose)
    try:
        if args.command == "demo":
            return _run_demo(args)
        parser.error(f"unknown command {args.command}")
    except ScannerError as e:
        print(f"scanner: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("scanner: interrupted; run the same command again to resume", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
