"""``scanner scan``: capture a session from a rig file (every frame to disk first), and reconstruct it.

Each station is reconstructed in a worker while the next one is captured
(:mod:`scanner.sessions.streaming`), so the mesh follows the last frame within
seconds; ``--no-stream`` captures everything first and reconstructs afterwards.

An interrupted scan (Ctrl-C, SIGTERM, a device fault) ends with one line
saying what happened and the exact command that resumes it.
"""

from __future__ import annotations

import argparse
import shlex
import signal
import sys
from pathlib import Path

from calibration.errors import ScannerError
from scanner.commands.args import int_at_least
from scanner.commands.view import add_view_options, live_view

NAME = "scan"


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread like Ctrl-C so every ``with`` block closes its devices."""


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("scan", help="capture a scan session from a rig file, then reconstruct it",
                       description="Capture every frame of a scan to a session folder (lossless Zstandard TIFF, a "
                                   "manifest, checksums), then reconstruct a mesh. An interrupted session is "
                                   "continued with --resume, without recapturing finished stations.")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--rig", type=Path, help="rig file (TOML; see examples/)")
    src.add_argument("--resume", type=Path, metavar="SESSION", help="continue an interrupted session")
    p.add_argument("--out", type=Path, help="new session folder (with --rig)")
    p.add_argument("--method", default=None, help="scan method (default: the rig file's [scan] method)")
    p.add_argument("--views", type=int_at_least(1), default=None, help="turntable stations (default: the rig file's)")
    p.add_argument("--new-pass", action="store_true",
                   help="with --resume: capture a further pass of the session (SESSION/pass_2, ...) after laying "
                        "the object down in another position; the passes are registered to each other and "
                        "fused, underside included (SESSION/mesh_passes.ply)")
    p.add_argument("--no-reconstruct", action="store_true", help="only capture")
    p.add_argument("--no-stream", action="store_true",
                   help="reconstruct after the whole capture instead of station by station during it")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    add_view_options(p)
    return p


def _resume_command(session: Path) -> str:
    return f"scanner scan --resume {shlex.quote(str(session))}"


def run(args: argparse.Namespace) -> int:
    if args.rig is not None and args.out is None:
        raise ScannerError("--rig needs --out SESSION (a new folder for the session)")
    if args.resume is not None and args.out is not None:
        raise ScannerError("--resume continues the session in place; drop --out")
    if args.new_pass and args.resume is None:
        raise ScannerError("--new-pass adds a pass to an existing session: give --resume SESSION")
    session_path = args.resume if args.resume is not None else args.out
    from scanner.progress.terminal import shown

    with live_view(args, session_path) as live, shown(not args.no_progress):
        code = _scan(args, session_path)
        if live is not None and code:
            live.finish(f"stopped (exit status {code})")
    return code


def _scan(args: argparse.Namespace, session_path: Path) -> int:
    from drivers.errors import DeviceError
    from scanner.sessions.capture import CaptureFault
    from scanner.sessions.start import resume_scan, start_scan

    previous = signal.getsignal(signal.SIGTERM)

    def on_term(signum, frame):
        raise Terminated()

    signal.signal(signal.SIGTERM, on_term)
    progress = not args.no_progress or args.view
    stream = None
    if not (args.no_reconstruct or args.no_stream):
        from scanner.sessions.streaming import StreamingReconstruction

        def stream(session):
            return StreamingReconstruction(session, progress=progress)
    try:
        if args.new_pass:
            from scanner.sessions.folder import Session
            from scanner.sessions.passes import add_pass, next_pass_folder

            folder = next_pass_folder(Session(args.resume))
            if not (folder / "session.json").exists() and sys.stdin.isatty():
                input(f"lay the object on the platform in a new position (e.g. on its side) for {folder.name}, "
                      f"then press Enter ")
            session_path = folder
            outcome = add_pass(args.resume, progress=progress)
        elif args.resume is not None:
            outcome = resume_scan(args.resume, method=args.method, views=args.views, progress=progress,
                                  stream=stream)
        else:
            outcome = start_scan(args.rig, args.out, method=args.method, views=args.views, progress=progress,
                                 stream=stream)
    except (CaptureFault, DeviceError) as e:
        if not (session_path / "session.json").exists():
            raise
        raise ScannerError(f"{e}; the session is intact: fix the cause, then resume with: "
                           f"{_resume_command(session_path)}") from None
    except KeyboardInterrupt as e:
        what = "terminated (SIGTERM)" if isinstance(e, Terminated) else "interrupted"
        if (session_path / "session.json").exists():
            print(f"scanner: {what}; the session is intact, resume with: {_resume_command(session_path)}",
                  file=sys.stderr)
        else:
            print(f"scanner: {what} before the session was created; start again", file=sys.stderr)
        return 143 if isinstance(e, Terminated) else 130
    finally:
        signal.signal(signal.SIGTERM, previous)
    summary = outcome.summary
    total = len(outcome.session.stations)
    print(f"session {session_path}: {total} stations ({len(summary.captured)} captured now, "
          f"{len(summary.skipped)} already)")
    if args.no_reconstruct:
        return 0
    from scanner.sessions.reconstruct import reconstruct_session

    try:
        if outcome.streaming is not None:
            result = outcome.streaming.finish()
        else:
            result = reconstruct_session(outcome.session, progress=progress)
    except KeyboardInterrupt:
        print(f"scanner: interrupted during reconstruction; the capture is complete, reconstruct with: "
              f"scanner reconstruct {shlex.quote(str(session_path))}", file=sys.stderr)
        return 130
    after = result.timings_s.get("mesh_after_last_frame")
    print(f"mesh: {session_path / 'mesh.ply'}  ({len(result.triangles)} triangles, "
          f"watertight: {result.mesh_stats.watertight}"
          + (f"; written {after:.1f} s after the last frame)" if after is not None else ")"))
    if args.new_pass:
        from scanner.sessions.passes import reconstruct_passes

        record = reconstruct_passes(args.resume, progress=progress)   # the first pass, then this one
        print(f"passes: {record['mesh']}  ({record['merged']} of {record['passes']} passes merged, "
              f"{record['mesh_stats']['triangles']} triangles, genus {record['mesh_stats']['genus']})")
    return 0
