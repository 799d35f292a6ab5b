"""``scanner devices``: list the cameras, OAK devices, serial ports and displays connected."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from dataclasses import asdict

NAME = "devices"


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("devices", help="list connected cameras, OAK devices, serial ports and displays",
                       description="List what is connected: UVC/V4L2 cameras, Luxonis OAK devices, serial "
                                   "ports (marking Arduino/CH340 boards that Ciclop and FabScan use) and "
                                   "displays a projector window can open on. Nothing is opened for long.")
    p.add_argument("--json", action="store_true", help="print a JSON list instead of a table")
    return p


def format_table(devices) -> str:
    """The devices as an aligned text table (one line per device, with a header)."""
    header = ("KIND", "BACKEND", "ID", "DESCRIPTION")
    rows = [header] + [(d.kind, d.backend, d.id, d.description) for d in devices]
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    return "\n".join("  ".join(r[i].ljust(widths[i]) for i in range(3)) + "  " + r[3] for r in rows)


@contextlib.contextmanager
def _native_output_to_stderr():
    """Send what native libraries print to the process's stdout (depthai logs a warning there when it
    is imported without USB access) to stderr, so that stdout holds only the listing (``--json``)."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:                 # no file descriptor 1: nothing to protect
        yield
        return
    try:
        os.dup2(2, 1)
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def run(args: argparse.Namespace, *, sources=None) -> int:
    from drivers.discovery import list_devices

    notes: list[str] = []
    with _native_output_to_stderr():
        devices = list_devices(sources=sources, notes=notes)
    if args.json:
        print(json.dumps([asdict(d) for d in devices], indent=1))
    elif not devices:
        print("no devices found (cameras, OAK devices, serial ports, displays); check cables and "
              "permissions (e.g. membership of the 'video' and 'dialout' groups)")
    else:
        print(format_table(devices))
    for note in notes:              # a backend whose library is missing: one line saying how to install it
        print(f"note: {note}", file=sys.stderr if args.json else sys.stdout)
    return 0
