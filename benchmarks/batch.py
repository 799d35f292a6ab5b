"""Benchmark: many sessions reconstructed as one Dask graph, with 1 and with 2 worker processes.

Captures ``--sessions`` small simulated sessions (built-in vase, ``--camera-width`` px,
``--views`` stations, a different seed each), reconstructs each alone with
``scanner reconstruct`` (the reference meshes), then runs ``scanner batch``'s graph
(:func:`scanner.batch.run.run_batch`) on a local cluster of 1 and of 2 worker
processes, alternating, ``--runs`` times each, and once more on a scheduler and 2
workers started as separate processes (``dask scheduler``, ``dask worker``),
that time with the evaluation against the ground truth. Every batch mesh is
compared with its reference (same vertex count, vertices within 1e-9 m, same
triangles). The last stdout line is one JSON object (keys in benchmarks/README.md).

    python benchmarks/batch.py [--sessions 8] [--views 8] [--camera-width 320] [--rig-profile ideal]
                               [--runs 3] [--keep DIR] [--no-scheduler]
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import log, rounded


def _bytes(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.rglob("*") if p.is_file())


def _load() -> float:
    return os.getloadavg()[0]


def capture(root: Path, n: int, views: int, width: int, profile: str = "ideal") -> list[Path]:
    """``n`` sessions of the simulated rig (``profile``: the ideal rig by default, as the batch tests use:
    a session captured by ``scanner scan`` without the demo's latency measurement keeps few points on
    the realistic rig, and registration aligns none of its view pairs, so its work is not a scan's)."""
    from scanner.demo.run import DemoOptions, rig_text
    from scanner.sessions.start import start_scan

    sessions = []
    for seed in range(n):
        rig = root / f"rig_{seed}.toml"
        rig.write_text(rig_text(DemoOptions(out_dir=root, views=views, camera_width=width, seed=seed,
                                            rig_profile=profile), "gray", None))
        out = root / "sessions" / f"vase_{seed}"
        if not (out / "session.json").exists():
            start_scan(rig, out, progress=False)
        sessions.append(out)
    return sessions


def references(root: Path, sessions: list[Path]) -> tuple[list[Path], list[float]]:
    """Each session reconstructed alone by the ``scanner reconstruct`` command (a process each)."""
    meshes, times = [], []
    for s in sessions:
        work = root / "reference" / s.name
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "scanner.cli", "reconstruct", str(s), "--workdir", str(work),
                        "--no-progress"], check=True, stdout=subprocess.DEVNULL)
        times.append(time.perf_counter() - t)
        meshes.append(work / "mesh.ply")
    return meshes, times


def batch(sessions: list[Path], out: Path, *, workers: int | None = None, scheduler: str | None = None,
          evaluate: bool = False):
    from scanner.batch.run import BatchOptions, run_batch

    shutil.rmtree(out, ignore_errors=True)
    load = _load()
    summary = run_batch(BatchOptions(sessions=tuple(map(str, sessions)), out_root=str(out), workers=workers,
                                     scheduler=scheduler, evaluate=evaluate, progress=False,
                                     dashboard_address="127.0.0.1:0"))
    if summary.failed:
        raise RuntimeError(f"sessions failed: {[(r.name, r.reason) for r in summary.failed]}")
    return summary, load


def identical(summary_out: Path, sessions: list[Path], refs: list[Path]) -> dict:
    from scanner.batch.compare import mesh_files_difference

    diffs = [mesh_files_difference(ref, summary_out / s.name / "mesh.ply") for s, ref in zip(sessions, refs)]
    return {"all_identical": all(d.identical(1e-9) for d in diffs),
            "max_vertex_distance_m": max(float("inf") if d.max_vertex_distance_m is None else d.max_vertex_distance_m
                                         for d in diffs),
            "same_triangles": all(d.same_triangles for d in diffs),
            "vertex_counts_equal": all(d.vertices[0] == d.vertices[1] for d in diffs)}


def per_stage(summary) -> dict:
    """Medians over sessions of CPU seconds per kind of task and of the stages' own timings."""
    rows = summary.rows
    cpu = {k: statistics.median(r.stage_cpu_s.get(k, 0.0) for r in rows) for k in rows[0].stage_cpu_s}
    stage = {k: statistics.median(r.stage_s.get(k, 0.0) for r in rows) for k in rows[0].stage_s}
    return {"cpu_s_per_session": cpu, "stage_s_per_session": stage,
            "cpu_s_per_session_total": statistics.median(r.cpu_s for r in rows)}


def warm_up_cpu_s(runs: int = 3) -> float:
    """Median CPU seconds of :func:`scanner.batch.warm.warm_up` in a fresh process (what each worker pays
    when it joins: the batch counts it as start-up)."""
    code = "from scanner.batch.warm import warm_up; print(warm_up())"
    return statistics.median(float(subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                                                  text=True).stdout.split()[-1]) for _ in range(runs))


def busy_fraction(summary) -> float:
    """Mean over the workers of the fraction of the graph's wall time each spent running tasks."""
    busy = summary.worker_busy_s()
    return statistics.mean(busy.values()) / summary.wall_s if busy and summary.wall_s > 0 else 0.0


def ideal_makespan(rows, workers: int) -> float:
    """The graph's makespan on ``workers`` dedicated cores if every task took its measured CPU time and
    nothing else did (no overhead): list scheduling with the batch's priorities
    (:func:`scanner.batch.run.priorities`). A limit from the graph's shape, not a measurement."""
    import heapq
    import itertools

    from scanner.batch.run import priorities

    n, seq = len(rows), itertools.count()
    ready = [(-priorities(k, n)[0], next(seq), k, "scan", cpu) for k, r in enumerate(rows)
             for cpu in r.task_cpu_s["scans"]]
    heapq.heapify(ready)
    left = {k: len(r.task_cpu_s["scans"]) for k, r in enumerate(rows)}
    running: list = []
    idle, now = workers, 0.0
    while ready or running:
        while idle and ready:
            _, _, k, kind, cpu = heapq.heappop(ready)
            heapq.heappush(running, (now + cpu, next(seq), k, kind))
            idle -= 1
        now, _, k, kind = heapq.heappop(running)
        idle += 1
        if kind == "scan":
            left[k] -= 1
            if left[k] == 0:
                heapq.heappush(ready, (-priorities(k, n)[1], next(seq), k, "fuse",
                                       rows[k].task_cpu_s["register_fuse"][0]))
    return now


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sessions", type=int, default=8)
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--camera-width", type=int, default=320)
    ap.add_argument("--rig-profile", default="ideal", choices=("ideal", "realistic", "harsh"),
                    help="the simulated rig's profile (sessions already in --keep DIR are reused as they are)")
    ap.add_argument("--runs", type=int, default=3, help="timed batches per worker count")
    ap.add_argument("--keep", type=Path, default=None, help="keep sessions and results here (reused if present)")
    ap.add_argument("--no-scheduler", action="store_true", help="skip the separate scheduler and workers")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    from scanner.batch.cluster import dask_processes

    tmp = None
    root = args.keep
    if root is None:
        tmp = tempfile.TemporaryDirectory()
        root = Path(tmp.name)
    root.mkdir(parents=True, exist_ok=True)
    result: dict = {"sessions": args.sessions, "views": args.views, "camera_width": args.camera_width,
                    "rig_profile": args.rig_profile,
                    "runs": args.runs, "cores": os.cpu_count()}
    t = time.perf_counter()
    sessions = capture(root, args.sessions, args.views, args.camera_width, args.rig_profile)
    result["capture_s"] = time.perf_counter() - t
    frames = sum(1 for s in sessions for f in (s / "frames").rglob("*") if f.suffix in (".png", ".tif", ".tiff"))
    result["frames_per_session"] = frames / len(sessions)
    result["frame_bytes_per_session"] = statistics.median(_bytes(s / "frames") for s in sessions)
    log(f"{len(sessions)} sessions captured ({result['capture_s']:.0f} s); references with scanner reconstruct")
    refs, ref_times = references(root, sessions)
    result["reconstruct_cli_s"] = {"per_session": ref_times, "total": sum(ref_times)}
    result["result_bytes_per_session"] = statistics.median(
        _bytes(r.parent) for r in refs)

    result["worker_warm_up_cpu_s"] = warm_up_cpu_s()
    walls: dict[int, list[float]] = {1: [], 2: []}
    loads: dict[int, list[float]] = {1: [], 2: []}
    startup: dict[int, list[float]] = {1: [], 2: []}
    cpu: dict[int, list[float]] = {1: [], 2: []}
    busy: dict[int, list[float]] = {1: [], 2: []}
    ideal: dict[int, list[float]] = {1: [], 2: []}
    checks, stages = {}, {}
    for run in range(args.runs):
        for workers in (1, 2):
            out = root / f"batch_{workers}w"
            summary, load = batch(sessions, out, workers=workers)
            walls[workers].append(summary.wall_s)
            startup[workers].append(summary.startup_s)
            loads[workers].append(load)
            cpu[workers].append(sum(r.cpu_s for r in summary.rows))
            busy[workers].append(busy_fraction(summary))
            ideal[workers].append(ideal_makespan(summary.rows, 1) / ideal_makespan(summary.rows, 2))
            checks[workers] = identical(out, sessions, refs)
            if workers == 1 and run == 0:
                stages = per_stage(summary)
            log(f"run {run + 1}/{args.runs}, {workers} worker(s): {summary.wall_s:.1f} s "
                f"(+{summary.startup_s:.1f} s start-up; tasks {cpu[workers][-1]:.1f} s CPU, workers busy "
                f"{100 * busy[workers][-1]:.0f}%; load {load:.1f}); identical: {checks[workers]['all_identical']}")
    median = {w: statistics.median(v) for w, v in walls.items()}
    with_startup = {w: [a + b for a, b in zip(walls[w], startup[w])] for w in walls}
    result["local_cluster"] = {
        f"{w}_workers": {"wall_s_median": median[w], "wall_s_runs": walls[w], "startup_s_runs": startup[w],
                         "wall_with_startup_s_median": statistics.median(with_startup[w]),
                         "task_cpu_s_median": statistics.median(cpu[w]), "task_cpu_s_runs": cpu[w],
                         "workers_busy_fraction_median": statistics.median(busy[w]),
                         "load_average_at_start": loads[w], "meshes": checks[w]} for w in (1, 2)}
    result["speedup_2_over_1"] = median[1] / median[2]
    result["speedup_runs"] = [a / b for a, b in zip(walls[1], walls[2])]
    result["speedup_2_over_1_with_startup"] = statistics.median(with_startup[1]) / statistics.median(with_startup[2])
    # The graph's own limit from the tasks' CPU times (of the 1-worker runs, and of the 2-worker runs,
    # whose tasks each take a little longer: two processes share the caches and memory).
    result["ideal_speedup_2_over_1_from_task_cpu"] = statistics.median(ideal[1])
    result["ideal_speedup_2_over_1_from_task_cpu_of_2_worker_runs"] = statistics.median(ideal[2])
    # What a quiet machine would show if each task's wall time were its CPU time and idle time
    # scaled with it: CPU / busy fraction per worker, 1 worker over 2 (load-independent, unlike walls).
    result["speedup_2_over_1_from_cpu_and_idle"] = \
        (statistics.median(cpu[1]) / statistics.median(busy[1])) / \
        (statistics.median(cpu[2]) / 2 / statistics.median(busy[2]))
    result["per_stage_1_worker"] = stages
    result["sessions_per_hour_2_workers"] = 3600.0 * args.sessions / median[2]

    if not args.no_scheduler:
        with dask_processes(2, nanny=True, dashboard=True) as cluster:
            out = root / "batch_scheduler"
            summary, load = batch(sessions, out, scheduler=cluster.address, evaluate=True)
            errors = [r.median_error_m for r in summary.rows if r.median_error_m is not None]
            result["separate_scheduler"] = {
                "address": cluster.address, "dashboard": cluster.dashboard, "workers": summary.cluster.workers,
                "wall_s_with_evaluation": summary.wall_s, "load_average_at_start": load,
                "meshes": identical(out, sessions, refs),
                "evaluate_cpu_s_per_session": statistics.median(r.stage_cpu_s.get("evaluate", 0.0)
                                                                for r in summary.rows),
                "median_error_m": {"median": statistics.median(errors), "max": max(errors)} if errors else None}
            log(f"separate scheduler: {summary.wall_s:.1f} s with evaluation")
    if tmp is not None:
        tmp.cleanup()
    result["all_meshes_identical"] = all(c["all_identical"] for c in checks.values()) and \
        result.get("separate_scheduler", {}).get("meshes", {}).get("all_identical", True)
    print(json.dumps(rounded(result, 4)))
    return 0 if result["all_meshes_identical"] else 1


if __name__ == "__main__":
    sys.exit(main())
