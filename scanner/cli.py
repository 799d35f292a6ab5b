"""The ``scanner`` command line.

Errors a user can fix (:class:`calibration.ScannerError`, bad options) are
printed as one line, ``scanner: error: ...``, with exit status 2; an interrupt
exits with 130 and says how to resume; anything else is a bug: one line,
``scanner: internal error: ...``, exit status 3, and the traceback only with ``-v``. Everything below this module logs
instead of printing. Each subcommand lives in its own module of
:mod:`scanner.commands`, listed in ``COMMANDS``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
import traceback

from calibration.errors import ScannerError

log = logging.getLogger("scanner")

#: Subcommand modules (in ``scanner.commands``), in the order ``scanner --help`` lists them.
COMMANDS = ["demo", "devices", "board", "calibrate", "calibration", "scan", "reconstruct", "merge", "batch",
            "stereo", "export", "view", "import_"]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, no usage dump
        self.exit(2, f"scanner: error: {message} (see 'scanner {self.prog.split(maxsplit=1)[-1]} --help')\n"
                  if " " in self.prog else f"scanner: error: {message} (see 'scanner --help')\n")


def _commands() -> dict:
    """Subcommand name (each module's ``NAME``; ``import_`` is ``import``) -> module."""
    modules = [importlib.import_module(f"scanner.commands.{name}") for name in COMMANDS]
    return {module.NAME: module for module in modules}


def build_parser() -> tuple[argparse.ArgumentParser, dict]:
    parser = _Parser(prog="scanner", description="Active-sensor 3D scanning, from capture to a metric PLY.")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    commands = _commands()
    for module in commands.values():
        module.add_parser(sub)
    return parser, commands


def _setup_logging(verbosity: int) -> None:
    from scanner.progress.terminal import BarSafeStream

    level = logging.WARNING if verbosity == 0 else logging.INFO if verbosity == 1 else logging.DEBUG
    # Log lines, and warnings turned into log lines, are written above any progress bar, never into it.
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s", stream=BarSafeStream())
    logging.captureWarnings(True)
    try:        # OpenCV's own log lines (e.g. about a damaged image) would be lines beside our one-line error
        import cv2
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR if verbosity < 2
                                      else cv2.utils.logging.LOG_LEVEL_INFO)
    except (ImportError, AttributeError):
        pass


def main(argv: list[str] | None = None) -> int:
    parser, commands = build_parser()
    args = parser.parse_args(argv)
    _setup_logging(args.verbose)
    try:
        return int(commands[args.command].run(args) or 0)
    except ScannerError as e:
        print(f"scanner: error: {_one_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("scanner: interrupted; run the same command again to resume", file=sys.stderr)
        return 130
    except MemoryError:
        print("scanner: error: out of memory; use smaller inputs or options (e.g. a lower resolution), "
              "or a machine with more memory", file=sys.stderr)
        return 3
    except Exception as e:          # a bug, not the user's doing: one line, the traceback only on request
        if args.verbose:
            traceback.print_exc()
        print(f"scanner: internal error: {type(e).__name__}: {_one_line(e)} (a bug in scanner; run again with "
              f"'scanner -v {args.command} ...' for the traceback and report it)", file=sys.stderr)
        return 3


def _one_line(error: BaseException) -> str:
    """The error's message on one line (a message of several lines would read as several errors)."""
    return " ".join(str(error).split()) or type(error).__name__


if __name__ == "__main__":
    sys.exit(main())
