"""``scanner batch SESSION_OR_GLOB...``: reconstruct many sessions in parallel on a Dask cluster."""

from __future__ import annotations

import argparse

from scanner.commands.args import int_at_least, name_values, positive_float

NAME = "batch"


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("batch", help="reconstruct many sessions in parallel on a Dask cluster",
                       description="Reconstruct every session named (session folders, demo folders, glob "
                                   "patterns; local paths or fsspec URLs such as s3://bucket/sessions/*) as one "
                                   "Dask task graph: a task per view, then registration and fusion per "
                                   "session. Results go where 'scanner reconstruct' writes them; sessions "
                                   "already reconstructed with the same settings are skipped.")
    p.add_argument("sessions", nargs="+", metavar="SESSION_OR_GLOB",
                   help="session folder, demo folder (its scan_*/ sessions) or a quoted glob pattern")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="address of a running Dask scheduler, e.g. tcp://host:8786 (its workers need "
                            "scanner installed and access to the sessions)")
    where.add_argument("--workers", type=int_at_least(1), default=None, metavar="N",
                       help="worker processes of the local cluster (default: one per core)")
    p.add_argument("--method-option", action="append", default=[], metavar="NAME=VALUE",
                   help="change an option of the sessions' scan method, as for 'scanner reconstruct' (repeatable)")
    p.add_argument("--voxel-mm", type=positive_float, default=None,
                   help="fusion voxel size in mm (default: from each session's camera resolution)")
    p.add_argument("--no-registration", action="store_true", help="trust the turntables' reported angles")
    p.add_argument("--out-root", default=None, metavar="DIR",
                   help="write each session's results to DIR/<name>/ instead of into the session (a path or URL)")
    p.add_argument("--force", action="store_true", help="reconstruct sessions that are already done again")
    p.add_argument("--no-evaluate", action="store_true",
                   help="skip the median error against the ground truth of simulated sessions")
    p.add_argument("--summary", default=None, metavar="FILE",
                   help="summary JSON (default: batch.json in --out-root, else in the current folder)")
    p.add_argument("--dashboard-address", default="127.0.0.1:8787", metavar="HOST:PORT",
                   help="where the local cluster serves the Dask dashboard (default 127.0.0.1:8787)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def run(args: argparse.Namespace) -> int:
    from scanner.batch.plan import ReconstructionSettings
    from scanner.batch.run import BatchOptions, run_batch
    from scanner.batch.storage import Location
    from scanner.progress.terminal import shown

    settings = ReconstructionSettings(method_options=name_values(args.method_option, option="--method-option"),
                                      voxel_m=None if args.voxel_mm is None else args.voxel_mm / 1000.0,
                                      register_views=not args.no_registration)
    summary_path = args.summary or str(Location.of(args.out_root) / "batch.json" if args.out_root
                                       else Location.of("batch.json"))

    def announce(info) -> None:
        where = f"{info.workers} local worker process(es)" if info.kind == "local" else \
            f"the scheduler at {info.address} ({info.workers} worker(s), {info.threads} thread(s))"
        print(f"batch on {where}; dashboard: {info.dashboard or 'none (install bokeh for it)'}", flush=True)

    with shown(not args.no_progress):
        summary = run_batch(BatchOptions(sessions=tuple(args.sessions), settings=settings, out_root=args.out_root,
                                         scheduler=args.scheduler, workers=args.workers, force=args.force,
                                         evaluate=not args.no_evaluate, progress=not args.no_progress,
                                         summary=summary_path, dashboard_address=args.dashboard_address),
                            announce=announce)
    print(summary.table())
    print(f"summary: {summary_path}")
    return 1 if summary.failed else 0
