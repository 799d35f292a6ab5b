"""The disk says no: full or read-only during capture and reconstruction, and frames damaged after capture.

Each ends in one line (exit status 2) naming the file, the cause and what to do, and leaves a
session that resumes. A full or read-only disk is simulated two ways: in-process, by making the
creation of files in one folder fail (every output goes through ``calibration.atomic_io``, whose
temporary file comes from ``tempfile.mkstemp``), and for real, on a small tmpfs mounted in a
private mount namespace (``unshare``; skipped where that is not allowed).
"""

from __future__ import annotations

import errno
import os
import re
import shutil
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

import pytest

from scanner.cli import main
from scanner.sessions.folder import Session
from tests.scanner.sessions.test_session_faults import RIG

RIG_TEXT = RIG.format(on_fault="stop", turntable="sim", port="")


def write_rig(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "rig.toml"
    path.write_text(RIG_TEXT)
    return path


@pytest.fixture
def refuse(monkeypatch):
    """``refuse(error, part)``: creating files in any folder whose path contains ``part`` fails with ``error``."""
    real = tempfile.mkstemp
    state = {}

    def mkstemp(*args, dir=None, **kwargs):
        if state and dir is not None and state["part"] in str(dir):
            raise OSError(state["errno"], os.strerror(state["errno"]), str(dir))
        return real(*args, dir=dir, **kwargs)

    monkeypatch.setattr(tempfile, "mkstemp", mkstemp)

    def set_(error: int | None, part: str = "") -> None:
        state.clear()
        if error is not None:
            state.update(errno=error, part=part)
    return set_


def one_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    return err[0]


@pytest.mark.parametrize("error, says", [(errno.ENOSPC, r"No space left on device .*free some space"),
                                         (errno.EROFS, r"Read-only file system .*make the folder writable")])
def test_a_disk_that_refuses_during_capture_stops_the_scan_and_it_resumes(tmp_path, refuse, capsys, error, says):
    rig = write_rig(tmp_path)
    refuse(error, "station_001")
    assert main(["scan", "--rig", str(rig), "--out", str(tmp_path / "S"), "--no-progress"]) == 2
    line = one_line(capsys)
    assert re.search(rf"station 1: {says}.*; the session is intact", line), line
    assert "MB free there" in line and "a station takes about" in line
    assert f"scanner scan --resume {tmp_path / 'S'}" in line
    session = Session(tmp_path / "S")
    assert session.completed_indices() == [0] and session.validate() == []
    refuse(None)                                     # space freed / the folder writable again
    reconstruct = [] if error == errno.ENOSPC else ["--no-reconstruct"]     # once is enough
    assert main(["scan", "--resume", str(tmp_path / "S"), "--no-progress", *reconstruct]) == 0
    assert Session(tmp_path / "S").completed_indices() == [0, 1, 2]
    assert (tmp_path / "S" / "mesh.ply").exists() == (not reconstruct)


def test_a_full_then_read_only_disk_during_reconstruction(tmp_path, refuse, capsys):
    rig = write_rig(tmp_path)
    refuse(errno.ENOSPC, os.sep + "scans")
    assert main(["scan", "--rig", str(rig), "--out", str(tmp_path / "S"), "--no-progress"]) == 2
    line = one_line(capsys)
    assert "No space left on device" in line and f"scanner reconstruct {tmp_path / 'S'}" in line
    assert "capture is complete" in line
    assert Session(tmp_path / "S").completed_indices() == [0, 1, 2]
    assert main(["reconstruct", str(tmp_path / "S"), "--no-progress"]) == 2      # still full
    line = one_line(capsys)
    assert "run the same command again" in line and f"writing {tmp_path / 'S' / 'scans'}" in line
    assert f"(in {tmp_path / 'S'}" in line and "MB free there" in line
    refuse(errno.EROFS, str(tmp_path / "S"))                                    # then read-only
    assert main(["reconstruct", str(tmp_path / "S"), "--no-progress"]) == 2
    assert re.search(r"Read-only file system writing .*: make the folder writable .*run the same command again",
                     one_line(capsys))
    assert Session(tmp_path / "S").validate() == []
    refuse(None)
    assert main(["reconstruct", str(tmp_path / "S"), "--no-progress"]) == 0
    assert (tmp_path / "S" / "mesh.ply").exists()


def test_a_read_only_output_folder_before_the_session_exists(tmp_path, refuse, capsys):
    rig = write_rig(tmp_path)
    refuse(errno.EROFS, str(tmp_path / "S"))
    assert main(["scan", "--rig", str(rig), "--out", str(tmp_path / "S"), "--no-progress"]) == 2
    assert "Read-only file system" in (line := one_line(capsys)) and "start the scan again" in line


def corrupt(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def test_a_frame_damaged_after_capture_is_named_and_its_station_recaptured(tmp_path, capsys):
    rig = write_rig(tmp_path)
    assert main(["scan", "--rig", str(rig), "--out", str(tmp_path / "S"), "--no-progress", "--no-reconstruct"]) == 0
    capsys.readouterr()
    session = Session(tmp_path / "S")
    frame = sorted(session.station_dir(1).glob("*_white*"))[0]
    corrupt(frame)
    assert main(["reconstruct", str(tmp_path / "S"), "--no-progress"]) == 2
    line = one_line(capsys)
    assert f"frame {frame} of station 1 is changed since it was captured" in line
    assert line.endswith(f"scanner scan --resume {tmp_path / 'S'} --recapture 1")
    other = sorted(session.station_dir(2).iterdir())[3]
    other.unlink()                                   # and another station loses a file
    assert main(["reconstruct", str(tmp_path / "S"), "--no-progress"]) == 2
    assert "damaged stations: 1, 2" in (line := one_line(capsys)) and line.endswith("--recapture 1,2")
    assert main(["scan", "--resume", str(tmp_path / "S"), "--recapture", "1,2", "--no-progress",
                 "--no-reconstruct"]) == 0
    assert "2 captured now, 1 already" in capsys.readouterr().out
    assert Session(tmp_path / "S").validate() == []
    assert main(["reconstruct", str(tmp_path / "S"), "--no-progress"]) == 0


def test_recapture_needs_resume_and_station_numbers(tmp_path, capsys):
    assert main(["scan", "--rig", "r.toml", "--out", str(tmp_path / "S"), "--recapture", "1"]) == 2
    assert "--recapture goes with --resume" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["scan", "--resume", str(tmp_path), "--recapture", "one"])
    assert "expected station numbers" in capsys.readouterr().err


def _can_mount_tmpfs() -> bool:
    if shutil.which("unshare") is None or not sys.platform.startswith("linux"):
        return False
    probe = subprocess.run(["unshare", "--user", "--map-root-user", "--mount", "sh", "-c",
                            "d=$(mktemp -d) && mount -t tmpfs -o size=1m tmpfs $d && umount $d"],
                           capture_output=True, timeout=30)
    return probe.returncode == 0


def _bytes(folder: Path) -> int:
    """What ``folder`` takes on a tmpfs: whole 4 KiB pages per file."""
    return sum(-(-p.stat().st_size // 4096) * 4096 for p in folder.rglob("*") if p.is_file())


@pytest.mark.slow
@pytest.mark.skipif(not _can_mount_tmpfs(), reason="needs unshare to mount a tmpfs in a private mount namespace")
def test_a_real_small_disk_fills_up_and_goes_read_only(tmp_path):
    """A tmpfs with room for the session and 1.5 stations: the scan stops with ENOSPC at station 1;
    with room again it resumes; remounted read-only, the reconstruction stops with EROFS."""
    rig = write_rig(tmp_path)
    assert main(["scan", "--rig", str(rig), "--out", str(tmp_path / "ref"), "--no-progress",
                 "--no-reconstruct"]) == 0                      # how much a session and a station take here
    ref = Session(tmp_path / "ref")
    station = max(_bytes(ref.station_dir(i)) for i in range(3))
    room = _bytes(tmp_path / "ref") - sum(_bytes(ref.station_dir(i)) for i in range(3)) + int(1.5 * station)
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    scanner = f"{sys.executable} -m scanner.cli"
    script = textwrap.dedent(f"""
        set -u
        mount -t tmpfs -o size=64m tmpfs {mnt}
        head -c $((64 * 1048576 - {room})) /dev/zero > {mnt}/filler
        {scanner} scan --rig {rig} --out {mnt}/S --no-progress --no-reconstruct; echo "exit=$?"
        rm {mnt}/filler
        {scanner} scan --resume {mnt}/S --no-progress --no-reconstruct; echo "exit=$?"
        mount -o remount,ro {mnt}
        {scanner} reconstruct {mnt}/S --no-progress; echo "exit=$?"
        ls {mnt}/S/frames/*/station.json | wc -l
    """)
    out = subprocess.run(["unshare", "--user", "--map-root-user", "--mount", "sh", "-c", script],
                         capture_output=True, text=True, timeout=600, cwd=Path(__file__).resolve().parents[3])
    log = out.stdout + out.stderr
    exits = [line for line in out.stdout.splitlines() if line.startswith("exit=")]
    assert exits == ["exit=2", "exit=0", "exit=2"], log
    assert re.search(r"station \d: No space left on device writing .*station_00\d.*resume with: scanner scan "
                     r"--resume", log), log
    assert "Read-only file system" in log and "make the folder writable" in log, log
    assert out.stdout.splitlines()[-1].strip() == "3", log
