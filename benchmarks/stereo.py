"""Two-view stereo on the Middlebury pairs: every matcher and OpenCV's StereoSGBM side by side.

    .venv/bin/python benchmarks/stereo.py [--pairs venus,teddy] [--runs 5] [--skip graphcut]
    .venv/bin/python benchmarks/stereo.py --tune        # the grid searches behind the defaults
    .venv/bin/python benchmarks/stereo.py --tune-planes # the sweeps behind the plane-refinement defaults

Per pair and method: bad-1.0 and bad-2.0 (share of pixels with known truth whose disparity is
wrong by more than 1 or 2 px, unmatched pixels counted as bad), the average error of the matched
ones, the share matched, and the in-process time (median of ``--runs``). Then the Done-when
comparison: ``scanner stereo LEFT RIGHT --max-disp N --out X.pfm`` run as whole processes for the
default method and for ``--method sgbm`` (whose defaults are the tuned StereoSGBM parameters),
alternating, after one warm-up each: the median wall times and their ratio, and the ratio of the
bad-2.0 figures. ``sgbm+fill`` shows StereoSGBM's map with our hole filling, to separate what
filling contributes; ``sgm-plain`` is the default without its plane refinement (``planes=False``).
Tuning data: synthetic pairs (among them the piecewise-planar scenes of
``tests/scanner/stereo/planar_scenes.py``) and Tsukuba only (``stereo_data.TUNING``);
Venus and Teddy are never used for tuning. The last line is JSON.
"""

from __future__ import annotations

import argparse
import functools
import itertools
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
from stereo_data import MIDDLEBURY, PLANAR_SEEDS, ROOT, TUNING, middlebury, planar, score, synthetic

from scanner.stereo import make_options, match, matcher_names, refine
from scanner.stereo.sgbm import SGBMOptions
from scanner.stereo.sgm import SGMOptions

#: The default matcher without its slanted-plane refinement of the filled pixels (the default before it).
PLAIN = SGMOptions(planes=False)


def log(*a):
    print(*a, file=sys.stderr, flush=True)


def tuning_pairs():
    return ([planar(s) for s in PLANAR_SEEDS] + [synthetic(s) for s in (1, 2, 3)]
            + [middlebury(n) for n in TUNING])


def _mean_bad2(method, options, pairs):
    return float(np.mean([score(match(p.left, p.right, method=method, max_disp=p.max_disp, options=options).disparity,
                                p.truth)["bad2"] for p in pairs]))


def tune_sgbm(pairs):
    grid = {"mode": ["sgbm", "hh", "3way"], "block_size": [3, 5, 7], "p_scale": [0.5, 1.0, 2.0],
            "uniqueness": [0, 5, 10], "speckle_window": [0, 100], "disp12_max_diff": [-1, 1],
            "pre_filter_cap": [15, 63], "pad": [False, True]}
    best = (np.inf, None)
    keys = list(grid)
    for n, values in enumerate(itertools.product(*grid.values())):
        opts = SGBMOptions(**dict(zip(keys, values)))
        v = _mean_bad2("sgbm", opts, pairs)
        if v < best[0]:
            best = (v, opts)
            log(f"sgbm {n}: {v:.4f} {asdict(opts)}")
    # Then the colour/grey choice and the speckle range around the best.
    for change in ({"colour": False}, {"speckle_range": 1}, {"speckle_range": 4}, {"pre_filter_cap": 31},
                   {"block_size": best[1].block_size + 2}, {"p_scale": best[1].p_scale * 1.5}):
        opts = replace(best[1], **change)
        v = _mean_bad2("sgbm", opts, pairs)
        if v < best[0]:
            best = (v, opts)
            log(f"sgbm refine: {v:.4f} {asdict(opts)}")
    return best


def tune_sgm(pairs):
    """Coordinate descent over the SGM options (each sweep tries every value of every option)."""
    grid = {"p1": [4.0, 8.0, 12.0, 16.0], "p2": [48.0, 64.0, 96.0, 128.0, 160.0, 200.0], "p2_edge": [0.0, 4.0, 8.0, 16.0, 32.0],
            "grad_weight": [0.0, 0.125, 0.25, 0.5], "census_window": [(5, 7), (7, 7), (7, 9)],
            "median": [0, 3, 5], "speckle_size": [0, 50, 100, 200], "lr_max_diff": [0.5, 1.0, 2.0],
            "subpixel": ["parabola", "equiangular"], "uniqueness": [0.0, 5.0]}
    best_opts = SGMOptions()
    best = _mean_bad2("sgm", best_opts, pairs)
    log(f"sgm start: {best:.4f}")
    for sweep in range(2):
        improved = False
        for key, values in grid.items():
            for v in values:
                try:
                    opts = replace(best_opts, **{key: v})
                except ValueError:
                    continue
                if opts == best_opts:
                    continue
                score_ = _mean_bad2("sgm", opts, pairs)
                if score_ < best - 1e-5:
                    best, best_opts, improved = score_, opts, True
                    log(f"sgm sweep {sweep} {key}={v}: {best:.4f}")
        if not improved:
            break
    return best, best_opts


def tune_planes(pairs):
    """One option at a time around the defaults: the sweeps behind the ``plane_*`` defaults of SGMOptions.

    Per setting, the mean bad-2.0 of the planar scenes, of the older synthetic pairs and of Tsukuba
    (a setting must not make Tsukuba worse than ``planes=False``), and the mean over all tuning pairs.
    """
    groups = {"planar": [p for p in pairs if p.name.startswith("planar")],
              "synthetic": [p for p in pairs if p.name.startswith("synthetic")],
              "tsukuba": [p for p in pairs if p.name == "tsukuba"]}
    grid = {"planes": [False], "plane_cell_px": [10, 12, 16], "plane_merge_colour": [0.0, 11.0, 17.0],
            "plane_min_inliers": [30, 100], "plane_min_inlier_share": [0.3, 0.5, 0.6],
            "plane_inlier_px": [1.0, 1.5, 3.0], "plane_occlusion_slack_px": [-1.0, 0.0, 3.0, 100.0]}
    rows = []
    for key, values in [("default", [None])] + list(grid.items()):
        for v in values:
            opts = SGMOptions() if v is None else replace(SGMOptions(), **{key: v})
            per = {g: [score(match(p.left, p.right, method="sgm", max_disp=p.max_disp, options=opts).disparity,
                             p.truth)["bad2"] for p in ps] for g, ps in groups.items()}
            row = {"setting": key if v is None else f"{key}={v}", **{g: float(np.mean(b)) for g, b in per.items() if b},
                   "all": float(np.mean(sum(per.values(), [])))}
            log(f"planes sweep {row}")
            rows.append(row)
    return rows


def _timed(fn, runs):
    out, times = None, []
    for _ in range(runs):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return out, float(statistics.median(times))


def _process(pair, method, runs, folder, extra=()):
    """Median wall time of ``scanner stereo`` as a whole process, after one warm-up."""
    cmd = [str(ROOT / ".venv" / "bin" / "scanner"), "stereo", str(pair.left_path), str(pair.right_path),
           "--max-disp", str(pair.max_disp), "--out", str(Path(folder) / f"{pair.name}_{method}.pfm"),
           "--method", method, *extra]
    subprocess.run(cmd, check=True, capture_output=True)
    times = []
    for _ in range(runs):
        c = resource.getrusage(resource.RUSAGE_CHILDREN)
        t = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True)
        wall = time.perf_counter() - t
        d = resource.getrusage(resource.RUSAGE_CHILDREN)
        times.append((wall, d.ru_utime + d.ru_stime - c.ru_utime - c.ru_stime))
    return times


def benchmark(pair_names, runs, skip, whole_only=False):
    results = {}
    for name in pair_names:
        pair = middlebury(name)
        log(f"{name}: {pair.left.shape[1]}x{pair.left.shape[0]}, disparities 0..{pair.max_disp - 1}")
        rows = {}
        for method in matcher_names():
            if method in skip or (whole_only and method not in ("sgm", "sgbm")):
                continue
            r, t = _timed(functools.partial(match, pair.left, pair.right, method=method, max_disp=pair.max_disp),
                          1 if method == "graphcut" else runs)
            rows[method] = {**score(r.disparity, pair.truth), "time_s": t}
            if r.filled.any():
                rows[method]["matched_before_filling"] = float(np.mean(r.matched[pair.truth > 0]))
            log(f"  {method:9s} {rows[method]}")
            if method == "sgm":       # the default before the plane refinement of the filled pixels
                r, t = _timed(functools.partial(match, pair.left, pair.right, method=method, max_disp=pair.max_disp,
                                                options=PLAIN), runs)
                rows["sgm-plain"] = {**score(r.disparity, pair.truth), "time_s": t}
                log(f"  sgm-plain {rows['sgm-plain']}")
            if method == "sgbm":
                why = np.where(np.isfinite(r.disparity), 0, refine.MISMATCHED).astype(np.uint8)
                filled, _ = refine.fill_holes(r.disparity, why)
                rows["sgbm+fill"] = {**score(filled, pair.truth), "time_s": None}
                log(f"  sgbm+fill {rows['sgbm+fill']}")
        with tempfile.TemporaryDirectory() as tmp:
            ours, plain, theirs = [], [], []
            for _ in range(runs):            # alternate, so all see the same machine load
                ours += _process(pair, "sgm", 1, tmp)
                plain += _process(pair, "sgm", 1, tmp, ("--option", "planes=false"))
                theirs += _process(pair, "sgbm", 1, tmp)
        whole = {}
        for key, runs_ in (("sgm", ours), ("sgm_plain", plain), ("sgbm", theirs)):
            whole[f"{key}_s"] = statistics.median(w for w, _ in runs_)
            whole[f"{key}_cpu_s"] = statistics.median(c for _, c in runs_)
        whole["time_ratio"] = whole["sgm_s"] / whole["sgbm_s"]
        whole["plain_time_ratio"] = whole["sgm_plain_s"] / whole["sgbm_s"]
        whole["cpu_ratio"] = whole["sgm_cpu_s"] / whole["sgbm_cpu_s"]
        whole["plain_cpu_ratio"] = whole["sgm_plain_cpu_s"] / whole["sgbm_cpu_s"]
        whole["plain_bad2_ratio"] = rows["sgm-plain"]["bad2"] / rows["sgbm"]["bad2"]
        whole["bad2_ratio"] = rows["sgm"]["bad2"] / rows["sgbm"]["bad2"]
        log(f"  whole processes: {whole}")
        results[name] = {"methods": rows, "whole_process": whole, "tuned_on": name in TUNING}
    return results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pairs", default=",".join(n for n in MIDDLEBURY if n not in TUNING))
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--skip", default="", help="methods to leave out, e.g. graphcut")
    ap.add_argument("--tune", action="store_true", help="run the grid searches on the tuning data instead")
    ap.add_argument("--tune-planes", action="store_true", help="sweep the plane-refinement options on the tuning "
                    "data instead, one at a time around the defaults")
    ap.add_argument("--whole-only", action="store_true", help="only the default, sgm-plain and sgbm, then the "
                    "whole-process comparison")
    args = ap.parse_args()
    if args.tune_planes:
        out = {"tuning_pairs": [p.name for p in tuning_pairs()], "planes_sweep": tune_planes(tuning_pairs())}
    elif args.tune:
        pairs = tuning_pairs()
        b_sgm, o_sgm = tune_sgm(pairs)
        b_sgbm, o_sgbm = tune_sgbm(pairs)
        out = {"tuning_pairs": [p.name for p in pairs], "sgm": {"bad2": b_sgm, "options": asdict(o_sgm)},
               "sgbm": {"bad2": b_sgbm, "options": asdict(o_sgbm)}}
    else:
        out = {"pairs": benchmark([p for p in args.pairs.split(",") if p], args.runs,
                                  {s for s in args.skip.split(",") if s}, args.whole_only),
               "defaults": {"sgm": asdict(make_options("sgm")), "sgbm": asdict(make_options("sgbm"))}}
    print(json.dumps(out, default=str))


if __name__ == "__main__":
    main()
