"""``scanner scan --resume SESSION --new-pass``: a further pass with the object laid down, merged with the first."""

from __future__ import annotations

import json

import numpy as np

from scanner.cli import main
from scanner.io.ply import read_ply
from tests.scanner.sessions.test_session import write_rig


def test_new_pass_is_a_session_of_its_own_and_is_merged(tmp_path, capsys):
    rig = write_rig(tmp_path, views=3)
    assert main(["scan", "--rig", str(rig), "--out", str(tmp_path / "S"), "--no-progress"]) == 0
    assert main(["scan", "--new-pass", "--out", str(tmp_path / "X"), "--rig", str(rig)]) == 2   # needs --resume
    assert main(["scan", "--resume", str(tmp_path / "S"), "--new-pass", "--no-progress"]) == 0
    out = capsys.readouterr().out
    second = tmp_path / "S" / "pass_2"
    assert (second / "session.json").exists() and "passes:" in out
    # The simulated operator laid the object down: the second pass's object is lower than it is tall upright.
    up = read_ply(tmp_path / "S" / "ground_truth" / "object_placed.ply").vertices
    down = read_ply(second / "ground_truth" / "object_placed.ply").vertices
    assert np.ptp(down[:, 2]) < 0.9 * np.ptp(up[:, 2]) and abs(down[:, 2].min()) < 1e-3
    record = json.loads((tmp_path / "S" / "passes.json").read_text())
    assert record["passes"] == 2 and record["platform_closure"] is False
    assert len(record["alignments"]) == 1 and (tmp_path / "S" / "mesh_passes.ply").exists()
