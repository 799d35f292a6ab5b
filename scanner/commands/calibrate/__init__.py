"""``scanner calibrate PART ...``: calibrate one part of a rig from images.

Each part is a module ``scanner.commands.calibrate.<part>`` defining ``NAME``,
``add_parser(sub)`` and ``run(args)``, listed in ``PARTS``.
"""

from __future__ import annotations

import argparse
import importlib

NAME = "calibrate"

#: Calibration parts, in the order ``scanner calibrate --help`` lists them.
PARTS = ["session", "camera", "projector", "turntable", "laser", "stereo"]


def _modules() -> dict:
    return {part: importlib.import_module(f"scanner.commands.calibrate.{part}") for part in PARTS}


def add_parser(sub) -> argparse.ArgumentParser:
    parser = sub.add_parser("calibrate", help="calibrate a camera, projector, turntable, laser or stereo pair",
                            description="Calibrate one part of a rig from images of a calibration board; "
                                        "each part writes (or updates) a rig calibration JSON file.")
    parts = parser.add_subparsers(dest="part", required=True, parser_class=type(parser))
    for module in _modules().values():
        module.add_parser(parts)
    return parser


def run(args: argparse.Namespace) -> int:
    return int(_modules()[args.part].run(args) or 0)
