"""The subcommands of ``scanner``, one module each.

Each module defines ``NAME``, ``add_parser(subparsers)`` (builds its argparse
sub-parser, importing nothing heavy) and ``run(args) -> int`` (imports what it
needs and does the work). :mod:`scanner.cli` lists them in ``COMMANDS``.
"""
