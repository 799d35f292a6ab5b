"""Benchmark: the one-shot colour-stripe decoder on the simulated rig at 1280x1024.

Renders the default simulated vase under the colour-stripe pattern with a
colour camera (``open_rig("sim", camera_colour=True)``), once grey
(uniform albedo) and once multi-coloured (``object_colour="patches"``), at
a few turntable angles, and compares the decoded projector columns with the
simulator's true ones over the lit object pixels.

Run from the project's environment::

    .venv/bin/python benchmarks/colour_decode.py [--stripe-px 6] [--angles 0,120,240] [--runs 3]

The last line on stdout is one JSON object; per object (``grey``, ``patches``):
``decoded`` (fraction of lit object pixels decoded), ``wrong`` (fraction of the
decoded ones more than 1 projector pixel off), ``gross`` (more than 4 px off),
``median_px`` (median absolute error, projector pixels), ``ms_per_frame``
(median decode time of one frame, after one warm-up) and the per-angle figures.
Progress goes to stderr.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit_json, log, time_ms

from drivers.registry import open_rig
from scanner.decoding.colour.decode import colour_stripe_sequence, decode_colour_stripes


def _views(colour: str, angles: list[float], stripe_px: int, width: int):
    """(frame, true projector x, lit object mask) at each angle."""
    opts = {"camera_width": width, "camera_colour": True}
    if colour == "patches":
        opts["object_colour"] = "patches"
    out = []
    with open_rig("sim", **opts) as rig:
        cal = rig.ground_truth.calibration()
        seq = colour_stripe_sequence(cal.projector.width, cal.projector.height, stripe_px=stripe_px)
        rig.turntable.set_motor(True)
        for a in angles:
            rig.turntable.rotate_to(a)
            rig.projector.show(seq.image())
            frame = rig.camera.capture().image
            xy, lit = rig.ground_truth.projector_coordinates()
            out.append((frame, xy[..., 0], lit & rig.ground_truth.object_mask()))
    return seq, out


def _measure(seq, views, runs: int) -> dict:
    decoded = wrong = gross = lit_total = 0
    errors, times, per_angle = [], [], []
    for frame, truth, lit in views:
        ms, _, dec = time_ms(lambda f=frame: decode_colour_stripes(f, seq), runs=runs)
        times.append(ms)
        ok = np.isfinite(dec.projector_x) & lit
        err = np.abs(dec.projector_x - truth)[ok]
        decoded += int(ok.sum())
        lit_total += int(lit.sum())
        wrong += int((err > 1).sum())
        gross += int((err > 4).sum())
        errors.append(err)
        per_angle.append({"decoded": ok.sum() / lit.sum(), "wrong": float((err > 1).mean()),
                          "median_px": float(np.median(err)), "ms": ms})
    err = np.concatenate(errors)
    return {"decoded": decoded / lit_total, "wrong": wrong / max(decoded, 1), "gross": gross / max(decoded, 1),
            "median_px": float(np.median(err)), "ms_per_frame": statistics.median(times), "views": per_angle}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--stripe-px", type=int, default=6)
    p.add_argument("--angles", default="0,120,240", help="turntable angles, degrees")
    p.add_argument("--camera-width", type=int, default=1280)
    p.add_argument("--runs", type=int, default=3, help="timed decodes per frame")
    args = p.parse_args()
    angles = [float(a) for a in args.angles.split(",")]
    result = {"camera_width": args.camera_width, "stripe_px": args.stripe_px, "angles_deg": angles}
    for colour in ("grey", "patches"):
        log(f"rendering the {colour} vase at {len(angles)} angles")
        seq, views = _views(colour, angles, args.stripe_px, args.camera_width)
        log(f"decoding ({args.runs} timed runs a frame)")
        result[colour] = _measure(seq, views, args.runs)
        result["camera"] = list(views[0][0].shape[1::-1])
    emit_json(result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
