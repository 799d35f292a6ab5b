"""``--keep-frames``: a reconstructed session loses its pattern frames, stays complete, resumes and reprocesses."""

import numpy as np
import pytest

from calibration.errors import ScannerError
from scanner.io.mesh import read_mesh
from scanner.sessions.folder import Session
from scanner.sessions.prune import prune_session_frames
from scanner.sessions.reconstruct import reconstruct_session
from scanner.sessions.start import resume_scan, start_scan
from tests.scanner.sessions.test_session import mtimes, write_rig


@pytest.fixture(scope="module")
def reconstructed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("prune")
    session = start_scan(write_rig(tmp), tmp / "S", progress=False).session
    reconstruct_session(session, progress=False)
    return tmp, session


def _frame_files(session: Session) -> list:
    return sorted(p for p in (session.path / "frames").rglob("*") if p.suffix in (".tif", ".png"))


def test_decoded_keeps_the_colour_frames_and_the_session_resumes_and_reprocesses(reconstructed):
    tmp, session = reconstructed
    before = read_mesh(session.path / "mesh.ply")
    size = sum(p.stat().st_size for p in _frame_files(session))
    freed = prune_session_frames(session, "decoded")
    kept = _frame_files(session)
    assert {p.stem[4:] for p in kept} == {"white", "black"} and len(kept) == 2 * len(session.stations)
    assert freed == size - sum(p.stat().st_size for p in kept) and freed > 0.9 * size
    session = Session(session.path)
    assert session.frames_removed and session.validate() == []
    stamps = mtimes(session.path / "frames")
    assert resume_scan(session.path, progress=False).summary.captured == []   # nothing captured again
    assert mtimes(session.path / "frames") == stamps
    with pytest.raises(ScannerError, match="--from-stage poses"):
        reconstruct_session(session, progress=False)
    with pytest.raises(ScannerError, match="was removed after it was used.*--keep-frames all"):
        session.load_frames(0, ["col_bit0"])
    assert session.load_frames(0, ["white", "black"]).shape[0] == 2
    again = reconstruct_session(session, progress=False, from_stage="poses", mesh_path=tmp / "again.ply")
    assert len(again.vertices) == len(before.vertices)
    assert np.abs(np.sort(again.vertices, axis=0) - np.sort(before.vertices, axis=0)).max() < 1e-6


def test_none_removes_every_frame_and_the_session_stays_complete(reconstructed):
    _, session = reconstructed
    prune_session_frames(session, "none")
    assert _frame_files(session) == []
    assert Session(session.path).validate() == [] and len(session.completed_indices()) == len(session.stations)


def test_a_session_without_range_scans_keeps_its_frames(tmp_path):
    session = start_scan(write_rig(tmp_path, views=3), tmp_path / "S", progress=False).session
    with pytest.raises(ScannerError, match="no range scans yet"):
        prune_session_frames(session, "decoded")
    with pytest.raises(ScannerError, match="keep-frames must be one of"):
        prune_session_frames(session, "some")
    assert len(_frame_files(session)) == sum(len(s.frames) for s in session.stations)
