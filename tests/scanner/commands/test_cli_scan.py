"""``scanner scan`` as a real process: killed, interrupted and resumed, it ends with the same mesh."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from scanner.cli import main
from scanner.geometry.range_scan import RangeScan
from scanner.io.ply import read_ply
from scanner.sessions.folder import Session
from scanner.sessions.reconstruct import reconstruct_session
from scanner.sessions.start import start_scan
from tests.paths import ROOT

RIG = """
[camera]
backend = "sim"
[projector]
backend = "sim"
[turntable]
backend = "sim"
[scan]
views = {views}
[sim]
camera_width = 64
seed = 4
"""


def write_rig(tmp_path: Path, views: int) -> Path:
    path = tmp_path / "rig.toml"
    path.write_text(RIG.format(views=views))
    return path


def start(*args: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "scanner.cli", "scan", *args, "--no-progress"], cwd=ROOT,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_stations(proc: subprocess.Popen, session: Path, count: int, timeout_s: float = 60.0) -> None:
    t0 = time.monotonic()
    while len(list(session.glob("frames/station_*/station.json"))) < count:
        assert proc.poll() is None, f"scan ended early: {proc.communicate()}"
        assert time.monotonic() - t0 < timeout_s, "no stations captured in time"
        time.sleep(0.005)


def assert_same_vertices(a: Path, b: Path) -> None:
    """The meshes have the same vertices (in any order). Measured: bit for bit; allowed: 1 µm, because
    the registration's parallel sums may change the last bits of a pose between runs."""
    va, vb = read_ply(a).vertices, read_ply(b).vertices
    assert va.shape == vb.shape
    assert cKDTree(va).query(vb)[0].max() <= 1e-6 and cKDTree(vb).query(va)[0].max() <= 1e-6


def checksums(session: Session) -> list[list[str]]:
    return [[f.sha256 for f in session.read_record(s.index).frames] for s in session.stations]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted scan of the rig file."""
    tmp = tmp_path_factory.mktemp("reference")
    rig = write_rig(tmp, 6)
    out = start_scan(rig, tmp / "A", progress=False)
    reconstruct_session(out.session, progress=False)
    return rig, out.session


def test_a_killed_scan_resumes_to_the_same_mesh_without_recapturing(reference, tmp_path):
    rig, ref = reference
    session_path = tmp_path / "B"
    proc = start("--rig", str(rig), "--out", str(session_path), "--no-reconstruct")
    wait_for_stations(proc, session_path, 2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL
    session = Session(session_path)
    assert session.validate() == []                        # nothing half-written is taken as good
    done = session.completed_indices()
    assert 2 <= len(done) < len(session.stations), "the scan finished before it was killed"
    before = {i: session.record_path(i).read_bytes() for i in done}

    resumed = subprocess.run([sys.executable, "-m", "scanner.cli", "scan", "--resume", str(session_path),
                              "--no-progress"], cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                             capture_output=True, text=True, check=False)
    assert resumed.returncode == 0, resumed.stderr
    assert session.validate() == [] and session.completed_indices() == list(range(len(session.stations)))
    assert {i: session.record_path(i).read_bytes() for i in done} == before      # not captured again
    runs = [json.loads(p.read_text()) for p in sorted((session_path / "runs").glob("run_*.json"),
                                                      key=lambda p: p.stat().st_mtime_ns)]
    assert len(runs) == 2 and runs[1]["already_captured"] == done
    assert sorted(runs[1]["to_capture"] + done) == list(range(len(session.stations)))
    first, second = runs[0]["run"], runs[1]["run"]
    assert [session.read_record(s.index).run for s in session.stations] == \
        [first if s.index in done else second for s in session.stations]
    # The same frames, range scans and mesh as the uninterrupted scan.
    assert checksums(session) == checksums(ref)
    for st in ref.stations:
        a = RangeScan.load(ref.path / "scans" / f"station_{st.index:03d}.npz")
        b = RangeScan.load(session_path / "scans" / f"station_{st.index:03d}.npz")
        assert np.array_equal(a.valid, b.valid) and np.array_equal(a.points[a.valid], b.points[b.valid])
    assert_same_vertices(session_path / "mesh.ply", ref.path / "mesh.ply")


def test_a_killed_streaming_scan_resumes_to_the_same_mesh(reference, tmp_path):
    """Killed while stations are reconstructed beside the capture: the session is as resumable as
    without streaming (the scans stage is not marked complete), and the resumed run, streaming the
    stations of the first run first, ends with the uninterrupted scan's range scans and mesh."""
    rig, ref = reference
    session_path = tmp_path / "S"
    proc = start("--rig", str(rig), "--out", str(session_path))
    wait_for_stations(proc, session_path, 3)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    session = Session(session_path)
    assert session.validate() == []
    done = session.completed_indices()
    assert 3 <= len(done) < len(session.stations), "the scan finished before it was killed"
    assert not (session_path / "scans" / "index.json").exists() and not (session_path / "mesh.ply").exists()

    resumed = subprocess.run([sys.executable, "-m", "scanner.cli", "scan", "--resume", str(session_path),
                              "--no-progress"], cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)),
                             capture_output=True, text=True, check=False)
    assert resumed.returncode == 0, resumed.stderr
    assert "s after the last frame" in resumed.stdout
    assert checksums(session) == checksums(ref)
    for st in ref.stations:
        a = RangeScan.load(ref.path / "scans" / f"station_{st.index:03d}.npz")
        b = RangeScan.load(session_path / "scans" / f"station_{st.index:03d}.npz")
        assert np.array_equal(a.valid, b.valid) and np.array_equal(a.points[a.valid], b.points[b.valid])
    record = json.loads((session_path / "reconstruction.json").read_text())
    assert 0 < record["timings_s"]["mesh_after_last_frame"] < 60
    assert_same_vertices(session_path / "mesh.ply", ref.path / "mesh.ply")


@pytest.mark.parametrize("sig, code, what", [(signal.SIGINT, 130, "interrupted"),
                                             (signal.SIGTERM, 143, r"terminated \(SIGTERM\)")])
def test_an_interrupted_scan_says_how_to_resume(tmp_path, sig, code, what):
    rig = write_rig(tmp_path, 5)
    session_path = tmp_path / "C"
    proc = start("--rig", str(rig), "--out", str(session_path), "--no-reconstruct")
    wait_for_stations(proc, session_path, 1)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    last = err.strip().splitlines()[-1]
    assert __import__("re").fullmatch(rf"scanner: {what}; the session is intact, resume with: "
                                      rf"scanner scan --resume {session_path}", last), err
    session = Session(session_path)
    assert session.validate() == [] and 1 <= len(session.completed_indices()) < 5
    assert main(["scan", "--resume", str(session_path), "--no-progress", "--no-reconstruct"]) == 0
    assert session.completed_indices() == list(range(5))


def test_scan_and_reconstruct_commands(reference, tmp_path, capsys):
    rig, ref = reference
    import shutil
    copy = tmp_path / "copy"
    shutil.copytree(ref.path, copy)
    for extra in (["--no-stream"], []):        # nothing left to capture: reconstructed after, or streamed
        (copy / "mesh.ply").unlink()
        assert main(["scan", "--resume", str(copy), "--no-progress", *extra]) == 0
        assert "0 captured now, 6 already" in capsys.readouterr().out
        assert_same_vertices(copy / "mesh.ply", ref.path / "mesh.ply")
    assert main(["reconstruct", str(ref.path), "--from-stage", "mesh", "--out", str(tmp_path / "m.ply"),
                 "--no-progress"]) == 0
    assert "mesh: " in capsys.readouterr().out
    assert_same_vertices(tmp_path / "m.ply", ref.path / "mesh.ply")
    assert main(["reconstruct", str(tmp_path), "--no-progress"]) == 2
    assert "is not a scan session" in capsys.readouterr().err
    assert main(["scan", "--rig", str(rig), "--no-progress"]) == 2
    assert "--rig needs --out" in capsys.readouterr().err
    assert main(["reconstruct", str(ref.path), "--method-option", "rows=false", "--no-progress"]) == 2
    assert "decides what was captured" in capsys.readouterr().err
