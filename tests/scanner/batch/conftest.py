"""One small captured session for the batch tests (copied, damaged or uploaded as each test needs),
and the mesh a single ``reconstruct_session`` makes of it."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from scanner.demo.run import DemoOptions, rig_text
from scanner.sessions.reconstruct import reconstruct_session
from scanner.sessions.start import start_scan

# 320 px wide, 6 views: small enough to be quick, large enough for ICP to align views (6 of 12 edges);
# the ideal rig: the batch mechanics are under test, not the rig's realism (on the realistic one these
# sessions, written without the demo's latency measurement, kept 6.4k points of 6 views).
RIG = rig_text(DemoOptions(out_dir=Path("."), views=6, camera_width=320, seed=3, rig_profile="ideal"), "gray", None)


@pytest.fixture(scope="session")
def captured(tmp_path_factory) -> Path:
    """A captured gray-code session (frames and ground truth only; never reconstructed in place)."""
    tmp = tmp_path_factory.mktemp("batch_session")
    (tmp / "rig.toml").write_text(RIG)
    start_scan(tmp / "rig.toml", tmp / "vase", progress=False)
    return tmp / "vase"


@pytest.fixture(scope="session")
def reference_mesh(captured, tmp_path_factory) -> Path:
    """The mesh of ``reconstruct_session`` alone (what ``scanner reconstruct`` makes)."""
    work = tmp_path_factory.mktemp("batch_reference")
    reconstruct_session(captured, progress=False, work_dir=work)
    return work / "mesh.ply"


def copy_session(captured: Path, to: Path) -> Path:
    """A copy of the session's frames (no reconstruction results)."""
    shutil.copytree(captured, to, ignore=shutil.ignore_patterns("scans", "mesh.ply", "poses.json",
                                                                 "reconstruction.json", "evaluation.json"))
    return to
