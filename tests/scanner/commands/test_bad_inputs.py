"""Every subcommand, given bad files, answers with one line and exit status 2: never a traceback.

The corpus (:mod:`tests.scanner.commands.bad_inputs`) is written once per seed; the development
seed's cases are the ones the readers were fixed against, the held-out seeds' were first run
after those fixes. Each case runs :func:`scanner.cli.main` in this process (a process per case
would cost ~3 s of imports each); one case also runs as a real ``scanner`` process.
"""

from __future__ import annotations

import logging
import subprocess
import sys

import pytest

from scanner.cli import main
from tests.bad_files import capture_small_session
from tests.scanner.commands.bad_inputs import DEVELOPMENT_SEEDS, HELD_OUT_SEEDS, corpus


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("bad_inputs")
    session = capture_small_session(tmp)
    return {seed: corpus(seed, tmp / f"seed_{seed}", session=session) for seed in DEVELOPMENT_SEEDS + HELD_OUT_SEEDS}


class _Served(Exception):
    """``scanner view`` started serving (it would wait for Ctrl-C): it took the bad input."""


def _run(argv, capfd, caplog) -> tuple[int, list[str]]:
    """Exit status and stderr's lines, the file descriptor's (so a C library's prints count) and the log's."""
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        try:
            code = main(list(argv))
        except SystemExit as e:             # argparse
            code = e.code
    err = capfd.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()] + [r.getMessage() for r in caplog.records]
    return code, lines


@pytest.mark.parametrize("seed", DEVELOPMENT_SEEDS + HELD_OUT_SEEDS,
                         ids=[f"development-{s}" for s in DEVELOPMENT_SEEDS] + [f"held-out-{s}" for s in HELD_OUT_SEEDS])
def test_every_bad_input_is_one_line_and_exit_2(cases, seed, capfd, caplog, monkeypatch):
    from scanner.commands import view

    def served():
        raise _Served()

    monkeypatch.setattr(view, "_wait_for_ctrl_c", served)
    monkeypatch.setattr("sys.stdin", open("/dev/null"))          # a prompt gets end-of-file, never waits
    failures = []
    for case in cases[seed]:
        try:
            code, lines = _run(case.argv, capfd, caplog)
        except _Served:
            code, lines = 0, ["served the bad input"]
        ok = code == 2 and len(lines) == 1 and lines[0].startswith("scanner: error:") and "Traceback" not in lines[0]
        if not ok:
            failures.append(f"{case.name}: exit {code}, stderr {lines}")
    commands = {c.argv[0] for c in cases[seed]}
    assert {"reconstruct", "scan", "calibrate", "calibration", "demo", "stereo", "merge", "view", "export"} <= commands
    assert not failures, f"{len(failures)} of {len(cases[seed])} cases:\n" + "\n".join(failures)


def test_a_real_process_prints_one_line(cases):
    case = next(c for c in cases[HELD_OUT_SEEDS[0]] if c.argv[0] == "calibration")
    r = subprocess.run([sys.executable, "-m", "scanner.cli", *case.argv], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr


def test_a_bug_is_one_line_with_a_hint_and_the_traceback_only_with_v(monkeypatch, capfd):
    from scanner.commands import export

    def broken(args):
        raise KeyError("an internal key")

    monkeypatch.setattr(export, "run", broken)
    assert main(["export", "x.ply", "--out", "y.stl"]) == 3
    err = capfd.readouterr().err
    assert err.count("\n") == 1 and "internal error" in err and "scanner -v export" in err and "Traceback" not in err
    assert main(["-v", "export", "x.ply", "--out", "y.stl"]) == 3
    assert "Traceback" in capfd.readouterr().err
