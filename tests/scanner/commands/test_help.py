"""Every command's ``--help`` reads as plain text: a description, no doubled percent signs, no Sphinx markup."""

import argparse
import re

import pytest

from scanner.cli import build_parser

# What leaks when a docstring or a %-escaped string is shown by argparse as it is.
_MARKUP = re.compile(r"``|:(mod|func|class|meth|attr|data):`|%%")


def _parsers(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, path + (name,))


ALL = list(_parsers(build_parser()[0]))


def test_the_walk_reaches_nested_commands():
    names = {" ".join(p) for p, _ in ALL}
    assert {"board", "calibrate session", "calibration import", "calibration export", "demo"} <= names


@pytest.mark.parametrize("path,parser", ALL, ids=[" ".join(p) or "scanner" for p, _ in ALL])
def test_help_is_plain_text_with_a_description(path, parser):
    text = parser.format_help()
    assert parser.description, f"'scanner {' '.join(path)}' has no description"
    bad = _MARKUP.search(text)
    assert bad is None, f"'scanner {' '.join(path)} --help' shows {bad.group(0)!r}:\n{text}"
