"""Benchmark: long simulated sessions, memory and disk per station (issue 14 item 5).

Two sessions of the simulated rig, each in its own process (so one's memory does not count
towards the other's):

* ``laser``: a laser-turntable session of ``--laser-stations`` stations (default 720, half a
  degree apart; two lasers, three frames a station) at ``--laser-width`` pixels;
* ``sl``: a Gray-code structured-light session of ``--sl-views`` views (default 200; column and
  row codes, 42 frames a view) at ``--sl-width`` pixels.

Each is captured through :func:`scanner.sessions.start.start_scan` (every station's frames
written to the session folder before the next station starts) and then, unless
``--no-reconstruct``, reconstructed by :func:`scanner.sessions.reconstruct.reconstruct_session`.
A progress sink samples the process's resident set size (``VmRSS`` of ``/proc/self/status``)
after every station of the capture and every range scan of the reconstruction, and counts the
station records on disk at each quarter (frames streamed to disk: ``on_disk == done``).

    python benchmarks/long_run.py [--laser-stations 720] [--sl-views 200] [--laser-width 160]
                                  [--sl-width 96] [--no-reconstruct] [--only laser|sl] [--keep DIR]

The last stdout line is one JSON object (keys in ``benchmarks/README.md``).
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import log, rounded

RIGS = {
    "laser": """
[camera]
backend = "sim"
[turntable]
backend = "sim"
[laser]
backend = "sim"
[scan]
method = "laser"
views = {views}
[sim]
seed = 0
camera_width = {width}
""",
    "sl": """
[camera]
backend = "sim"
[projector]
backend = "sim"
[turntable]
backend = "sim"
[scan]
method = "gray"
views = {views}
[sim]
seed = 0
camera_width = {width}
""",
}


def rss_mb() -> float:
    """The resident set size now, MB (``ru_maxrss``, the peak so far, where /proc is missing)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


class Sampler:
    """A progress sink: the peak RSS during each unit of the tasks of ``stages`` (stage -> [(done, total, MB, t)]).

    A thread reads the RSS every ``period_s``, so a peak inside a station counts, not only the RSS
    between stations.
    """

    def __init__(self, session: Path, stages: tuple[str, ...], *, period_s: float = 0.02) -> None:
        self.session = session
        self.stages = stages
        self.samples: dict[str, list[tuple[int, int, float, float]]] = {s: [] for s in stages}
        self.on_disk: list[tuple[int, int]] = []        # (stations done, station records on disk)
        self._peak = rss_mb()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, args=(period_s,), daemon=True)
        self._thread.start()

    def _poll(self, period_s: float) -> None:
        while not self._stop.wait(period_s):
            now = rss_mb()
            with self._lock:
                self._peak = max(self._peak, now)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()

    def _take_peak(self) -> float:
        now = rss_mb()
        with self._lock:
            peak, self._peak = max(self._peak, now), now
        return peak

    def handle(self, event) -> None:
        stage = getattr(event, "stage", None)
        if stage not in self.stages or event.kind not in ("start", "update") or not event.total:
            return
        rows = self.samples[stage]
        if event.kind == "start" or (rows and rows[-1][0] == event.done):
            self._take_peak()                           # a unit starts: its peak is measured from here
            return
        rows.append((event.done, event.total, self._take_peak(), time.perf_counter()))
        if stage == "capture" and event.done in {event.total * q // 4 for q in range(1, 5)}:
            self.on_disk.append((event.done, len(list(self.session.glob("frames/station_*/station.json")))))


def quarters(rows: list[tuple[int, int, float, float]]) -> dict:
    """Peak RSS within each quarter of the units, its growth from the first quarter to the end, and the rate."""
    total = rows[-1][1]
    peaks, rates = [], []
    for q in range(4):
        part = [r for r in rows if q * total / 4 < r[0] <= (q + 1) * total / 4]
        peaks.append(max(r[2] for r in part))
        if len(part) > 1:
            rates.append((part[-1][0] - part[0][0]) / max(part[-1][3] - part[0][3], 1e-9))
    return {"peak_rss_mb_per_quarter": peaks, "rss_growth_q1_to_end": (max(peaks[1:]) - peaks[0]) / peaks[0],
            "rss_growth_q1_to_end_mb": max(peaks[1:]) - peaks[0], "units_per_s_per_quarter": rates,
            "rss_at_first_unit_mb": rows[0][2], "units": total}


def disk_bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def run_one(kind: str, views: int, width: int, reconstruct: bool, top: Path, *, stream: bool = False) -> dict:
    """One session in this process: capture (and reconstruct) it, sampling memory. ``stream``: as
    ``scanner scan`` does by default, each station is reconstructed in a worker during the capture
    (methods with independent stations; the capture's quarters then include what the worker holds)."""
    from scanner.progress.events import subscribed
    from scanner.sessions.reconstruct import reconstruct_session
    from scanner.sessions.start import start_scan
    from scanner.sessions.streaming import StreamingReconstruction

    rig = top / f"{kind}.toml"
    rig.write_text(RIGS[kind].format(views=views, width=width))
    out = top / kind
    start_rss = rss_mb()
    sampler = Sampler(out, ("capture", "range_scans"))
    try:
        with subscribed(sampler):
            t = time.perf_counter()
            streamer = (lambda session: StreamingReconstruction(session, progress=True)) if stream else None
            outcome = start_scan(rig, out, progress=True, stream=streamer if reconstruct else None)
            capture_s = time.perf_counter() - t
            n = len(outcome.session.stations)
            result = {"kind": kind, "stations": n, "camera_width": width, "rss_before_capture_mb": start_rss,
                      "streamed_reconstruction": bool(outcome.streaming is not None
                                                      and outcome.streaming.enabled),
                      "frame_format": outcome.session.manifest.frame_format,
                      "capture_s": capture_s, "stations_per_s": n / capture_s,
                      "frame_bytes_per_station": disk_bytes(out / "frames") / n,
                      "session_bytes_per_station": disk_bytes(out) / n,
                      "frames_per_station": len(outcome.session.stations[0].frames),
                      # What keeping a station's frames in memory would cost (8-bit grey, a lower bound).
                      "raw_frame_bytes_per_station": (len(outcome.session.stations[0].frames)
                                                      * int(np.prod(outcome.session.manifest.camera_size))),
                      "streamed_to_disk": [{"done": d, "on_disk": k} for d, k in sampler.on_disk],
                      "capture": quarters(sampler.samples["capture"])}
            if reconstruct:
                t = time.perf_counter()
                if outcome.streaming is not None:
                    rec = outcome.streaming.finish()        # range scans were made during the capture
                else:
                    rec = reconstruct_session(outcome.session, progress=True)
                result["reconstruct_s"] = time.perf_counter() - t
                if not result["streamed_reconstruction"]:
                    result["range_scans"] = quarters(sampler.samples["range_scans"])
                result["mesh_triangles"] = len(rec.triangles)
                result["session_bytes_per_station_after_reconstruction"] = disk_bytes(out) / n
    finally:
        sampler.close()
    result["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return result


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--laser-stations", type=int, default=720)
    p.add_argument("--sl-views", type=int, default=200)
    p.add_argument("--laser-width", type=int, default=160)
    p.add_argument("--sl-width", type=int, default=96)
    p.add_argument("--no-reconstruct", action="store_true")
    p.add_argument("--stream", action="store_true",
                   help="reconstruct each station during the capture, as 'scanner scan' does by default")
    p.add_argument("--only", choices=tuple(RIGS), default=None)
    p.add_argument("--keep", type=Path, default=None, help="keep the sessions in this folder")
    p.add_argument("--child", choices=tuple(RIGS), default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    top = args.keep or Path(tempfile.mkdtemp(prefix="long_run_"))
    top.mkdir(parents=True, exist_ok=True)
    try:
        if args.child is not None:
            views = args.laser_stations if args.child == "laser" else args.sl_views
            width = args.laser_width if args.child == "laser" else args.sl_width
            print(json.dumps(rounded(run_one(args.child, views, width, not args.no_reconstruct, top,
                                             stream=args.stream))))
            return 0
        results = {}
        for kind in [args.only] if args.only else [k for k in RIGS if (args.laser_stations if k == "laser"
                                                                       else args.sl_views) > 0]:
            log(f"{kind} session ...")
            cmd = [sys.executable, __file__, "--child", kind, "--laser-stations", str(args.laser_stations),
                   "--sl-views", str(args.sl_views), "--laser-width", str(args.laser_width),
                   "--sl-width", str(args.sl_width), "--keep", str(top)]
            cmd += ["--no-reconstruct"] * args.no_reconstruct + ["--stream"] * args.stream
            out = subprocess.run(cmd, capture_output=True, text=True)
            if out.returncode != 0:
                sys.stderr.write(out.stderr)
                results[kind] = {"error": out.stderr.strip().splitlines()[-1] if out.stderr.strip() else "failed"}
                continue
            results[kind] = json.loads(out.stdout.strip().splitlines()[-1])
            c = results[kind]["capture"]
            log(f"{kind}: capture peak RSS per quarter {c['peak_rss_mb_per_quarter']} MB, growth "
                f"{100 * c['rss_growth_q1_to_end']:.1f} %, {results[kind]['stations_per_s']} stations/s")
        runs = [r for k, r in results.items() if k in RIGS]
        results["bounded_capture"] = all(r.get("capture", {}).get("rss_growth_q1_to_end", 1.0) < 0.10 for r in runs)
        results["bounded_reconstruction"] = (None if args.no_reconstruct else all(
            r["capture" if r.get("streamed_reconstruction") else "range_scans"].get("rss_growth_q1_to_end", 1.0)
            < 0.10 for r in runs if "error" not in r) and all("error" not in r for r in runs))
        print(json.dumps(results))
        return 0 if results["bounded_capture"] and results["bounded_reconstruction"] is not False else 1
    finally:
        if args.keep is None:
            shutil.rmtree(top, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
