"""``scanner calibration import|export``: OpenCV FileStorage YAML/XML to and from a rig calibration JSON."""

from __future__ import annotations

import argparse
from pathlib import Path

from calibration.errors import ScannerError
from scanner.commands.args import image_size

NAME = "calibration"


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("calibration", help="import or export a calibration as OpenCV YAML/XML",
                       description="Convert between a rig calibration JSON and OpenCV FileStorage YAML/XML "
                                   "(camera_matrix, distortion_coefficients, image size; R, T, E, F for stereo).")
    verbs = p.add_subparsers(dest="verb", required=True, parser_class=type(p))
    imp = verbs.add_parser("import", help="OpenCV YAML/XML -> rig calibration JSON",
                           description="Read a camera (or stereo pair) calibration from OpenCV FileStorage "
                                       "YAML/XML (camera_matrix, distortion_coefficients, image_width/height; "
                                       "R, T for a stereo pair) and write it as a rig calibration JSON that "
                                       "'scanner scan' and 'scanner reconstruct' use.")
    imp.add_argument("file", type=Path, help="OpenCV FileStorage .yaml/.yml/.xml")
    imp.add_argument("--out", required=True, type=Path, help="rig calibration JSON to write")
    imp.add_argument("--translation-unit", choices=("m", "mm"), default="m",
                     help="unit of a stereo pair's T in the file (OpenCV writes the board's units; default m)")
    imp.add_argument("--image-size", type=image_size, default=None, metavar="WIDTHxHEIGHT",
                     help="image size, when the file does not record it")
    exp = verbs.add_parser("export", help="rig calibration JSON -> OpenCV YAML/XML",
                           description="Write a rig calibration JSON's camera (and its stereo pair, if any) with "
                                       "OpenCV's standard keys as FileStorage YAML or XML, chosen by the "
                                       "extension of --out (the projector and turntable stay in the JSON only).")
    exp.add_argument("file", type=Path, help="rig calibration JSON")
    exp.add_argument("--out", required=True, type=Path, help=".yaml, .yml or .xml file to write")
    return p


def run(args: argparse.Namespace) -> int:
    from calibration.opencv_storage import read_opencv, write_opencv
    from calibration.rig_calibration import RigCalibration

    if args.verb == "import":
        rig = read_opencv(args.file, image_size=args.image_size, translation_unit=args.translation_unit)
        rig.save(args.out)
        k = rig.camera.K
        print(f"imported {args.file}: {rig.camera.width}x{rig.camera.height}, fx {k[0, 0]:.2f} fy {k[1, 1]:.2f} "
              f"cx {k[0, 2]:.2f} cy {k[1, 2]:.2f}{', with stereo pair' if rig.stereo else ''} -> {args.out}")
        return 0
    if args.verb == "export":
        write_opencv(RigCalibration.load(args.file), args.out)
        print(f"exported {args.file} -> {args.out}")
        return 0
    raise ScannerError(f"unknown verb {args.verb!r}; use import or export")
