"""Benchmark: ``scanner demo --quick`` end to end, wall and CPU time, as a user runs it.

Runs the command (a fresh process, so imports count) ``--runs`` times into new
temporary folders and prints one JSON object last: the median wall time, the
median CPU time of the process (user + system, which bounds the wall time on an
idle machine with as many cores as the process keeps busy), the machine's load
average before each run, the report's stage timings and figures of the last
run, and the disk the folder takes with ``--keep-frames decoded``.

    python benchmarks/quick_demo.py [--runs 3] [--rig-option NAME=VALUE ...]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import log, rounded

TARGET_S = 30.0


def _folder_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--rig-option", action="append", default=[], metavar="NAME=VALUE")
    args = ap.parse_args()
    scanner = Path(sys.executable).with_name("scanner")
    walls, cpus, loads, report, size = [], [], [], {}, 0
    for k in range(args.runs):
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp) / "quick"
            cmd = [str(scanner), "demo", "--quick", "--out", str(out)]
            cmd += [a for opt in args.rig_option for a in ("--rig-option", opt)]
            loads.append(os.getloadavg()[0])
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            walls.append(time.perf_counter() - t0)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append((after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime))
            log(f"run {k + 1}: wall {walls[-1]:.1f} s, cpu {cpus[-1]:.1f} s, load {loads[-1]:.1f}")
            report = json.loads((out / "report.json").read_text())
            size = _folder_bytes(out)
    acc, colour = report["accuracy"], report.get("colour") or {}
    result = {
        "wall_s_median": statistics.median(walls), "cpu_s_median": statistics.median(cpus),
        "target_s": TARGET_S, "wall_s": walls, "cpu_s": cpus, "load_average_before": loads,
        "cores": os.cpu_count(), "timings_s": report["timings_s"], "disk_mb": size / 1e6,
        "camera": report["methods"][report["method"]]["camera"], "views": report["views"],
        "median_error_mm": None if acc["accuracy_median_m"] is None else acc["accuracy_median_m"] * 1000,
        "completeness": acc["completeness"], "f_score": acc["f_score"], "watertight": report["mesh"]["watertight"],
        "colour_delta_e_median": colour.get("delta_e_median"), "colour_exposure_gain": colour.get("exposure_gain"),
        "colour_delta_e_median_as_stored": colour.get("delta_e_median_as_stored"), "rig_options": args.rig_option,
    }
    print(json.dumps(rounded(result)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
