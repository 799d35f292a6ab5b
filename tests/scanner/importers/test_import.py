"""``scanner import``: a synthetic desktop-turntable folder becomes a session, byte for byte; bad input, one line.

The frames here are random images (the calibration is given with ``--calibration``), so these
tests cover the session writing, its checks and resuming; the real capture's calibration and
reconstruction are in ``test_desktop_turntable_real.py``.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from calibration import frames
from calibration.camera_model import CameraModel
from calibration.errors import ScannerError
from calibration.rig_calibration import LaserPlane, RigCalibration
from scanner.cli import main
from scanner.importers import import_capture
from scanner.sessions.folder import Session
from scanner.sessions.reconstruct import default_options
from scanner.sessions.rig_file import parse_rig_file

STEPS = 48                  # the laser method wants 3 stops per sector (16 sectors)


def _jpeg(path: Path, seed: int, size=(64, 48)) -> None:
    img = np.random.default_rng(seed).integers(0, 255, (size[1], size[0], 3), dtype=np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), img)


@pytest.fixture
def source(tmp_path) -> Path:
    root = tmp_path / "capture"
    for k in range(1, STEPS + 1):
        _jpeg(root / "scan_frames" / f"step_num{k}.jpg", k)
    for k in range(3):
        _jpeg(root / "camera_calib_images" / f"Image{k}.jpg", 100 + k)
        _jpeg(root / "laser_calib_images" / f"Image{k}.jpg", 200 + k)
    for k in (1, 3, 5):
        _jpeg(root / "table_frames" / f"step_num_table{k}.jpg", 300 + k)
    return root


@pytest.fixture
def calibration_file(tmp_path) -> Path:
    cam = CameraModel(64, 48, np.array([[60.0, 0, 31.5], [0, 60.0, 23.5], [0, 0, 1]]))
    cal = RigCalibration(cam, camera_from_base=frames.invert(frames.look_at([0, -0.4, 0.15], [0, 0, 0.03])),
                         laser_planes=[LaserPlane(np.array([0.9, -0.1, 0.42]) / np.linalg.norm([0.9, -0.1, 0.42]),
                                                  0.17)],
                         quality={"turntable": {"sense": "counter-clockwise"}}, source="test")
    path = tmp_path / "rig.json"
    cal.save(path)
    return path


def _digests(folder: Path) -> dict[str, tuple[str, float]]:
    return {str(p.relative_to(folder)): (hashlib.sha256(p.read_bytes()).hexdigest(), p.stat().st_mtime)
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _import(source: Path, out: Path, calibration: Path, *extra: str) -> int:
    return main(["import", str(source), "--out", str(out), "--calibration", str(calibration), "--no-progress",
                 *extra])


def test_frames_are_copied_unchanged_and_the_source_is_only_read(source, calibration_file, tmp_path, capsys):
    before = _digests(source)
    out = tmp_path / "session"
    assert _import(source, out, calibration_file) == 0
    assert "scanner reconstruct" in capsys.readouterr().out
    assert _digests(source) == before
    session = Session(out)
    assert [s.angle_deg for s in session.stations] == pytest.approx([7.5 * k for k in range(STEPS)])
    assert session.manifest.method == "laser"
    assert session.manifest.method_options == {"lasers": 1, "off_frame": False}
    assert session.validate() == []
    for k in range(STEPS):
        rec = session.read_record(k)
        src = source / "scan_frames" / f"step_num{k + 1}.jpg"
        assert rec.frames[0].sha256 == hashlib.sha256(src.read_bytes()).hexdigest()
        frame = session.load_frames(k, ["laser0"])[0]
        assert np.array_equal(frame, cv2.cvtColor(cv2.imread(str(src)), cv2.COLOR_BGR2RGB))
    rig = parse_rig_file((out / "rig.toml").read_text(), path=out / "rig.toml")
    assert rig.scan.method == "laser" and dict(rig.scan.options)["channel"] == 1
    record = json.loads((out / "import.json").read_text())
    assert record["format"] == "desktop-turntable" and len(record["files"]) == STEPS
    # The voxel reconstruct defaults to: 1.5 pixels' footprint at the axis (0.4 m / 60 px: 10 mm, at most 4).
    assert session.manifest.devices["import"]["voxel_mm"] == 4.0
    assert default_options(session).voxel_m == pytest.approx(0.004)


def test_an_interrupted_import_resumes_and_keeps_what_was_copied(source, calibration_file, tmp_path):
    out = tmp_path / "session"
    assert _import(source, out, calibration_file) == 0
    kept = (out / "frames" / "station_001" / "station.json").read_text()
    (out / "frames" / "station_005" / "station.json").unlink()        # killed while copying station 5
    (out / "import.json").unlink()
    assert _import(source, out, calibration_file) == 0
    assert Session(out).validate() == [] and len(Session(out).completed_indices()) == STEPS
    assert (out / "frames" / "station_001" / "station.json").read_text() == kept
    assert (out / "import.json").exists()
    other = RigCalibration.load(calibration_file)
    other.laser_planes[0] = LaserPlane(other.laser_planes[0].normal, 0.18)
    other.save(tmp_path / "other.json")
    with pytest.raises(ScannerError, match="another calibration"):
        import_capture(source, out, calibration=other)


def test_an_imported_session_has_nothing_to_capture(source, calibration_file, tmp_path, capsys):
    out = tmp_path / "session"
    assert _import(source, out, calibration_file) == 0
    capsys.readouterr()
    assert main(["scan", "--resume", str(out)]) == 2
    assert "nothing to capture" in capsys.readouterr().err


def test_clockwise_steps_give_negative_angles(source, calibration_file, tmp_path):
    out = tmp_path / "session"
    assert _import(source, out, calibration_file, "--option", "direction=cw", "--option", "step_deg=1.125") == 0
    assert [s.angle_deg for s in Session(out).stations] == pytest.approx([-1.125 * k for k in range(STEPS)])


def _error(capsys, code) -> str:
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.startswith("scanner: error:")]
    assert len(lines) == 1, err
    return lines[0]


def test_bad_input_is_one_clear_line(source, calibration_file, tmp_path, capsys):
    out = tmp_path / "session"
    assert "is not a folder" in _error(capsys, _import(tmp_path / "nowhere", out, calibration_file))
    (tmp_path / "empty").mkdir()
    assert "--format" in _error(capsys, _import(tmp_path / "empty", out, calibration_file))
    assert "unknown import format" in _error(capsys, _import(source, out, calibration_file, "--format", "nope"))
    assert "unknown option" in _error(capsys, _import(source, out, calibration_file, "--option", "colour=red"))
    assert "laser_colour" in _error(capsys, _import(source, out, calibration_file, "--option", "laser_colour=pink"))
    assert "inside the source" in _error(capsys, _import(source, source / "session", calibration_file))
    (source / "scan_frames" / "step_num4.jpg").rename(tmp_path / "moved.jpg")
    assert "step_num4 is missing" in _error(capsys, _import(source, out, calibration_file))
    (tmp_path / "moved.jpg").rename(source / "scan_frames" / "step_num4.jpg")
    (source / "table_frames" / "step_num_table5.jpg").unlink()
    assert "3 or more steps" in _error(capsys, _import(source, out, calibration_file))
    _jpeg(source / "table_frames" / "step_num_table5.jpg", 0)
    (source / "scan_frames" / "step_num6.jpg").write_bytes(b"not a jpeg")
    assert "step_num6.jpg" in _error(capsys, _import(source, out, calibration_file))
    _jpeg(source / "scan_frames" / "step_num6.jpg", 6, size=(32, 24))
    assert "step_num6.jpg is not 64x48" in _error(capsys, _import(source, out, calibration_file))
    assert not out.exists() and not (source / "session").exists()         # checked before anything is written


def test_another_session_in_out_is_not_overwritten(source, calibration_file, tmp_path, capsys):
    out = tmp_path / "session"
    assert _import(source, out, calibration_file) == 0
    other = tmp_path / "other"
    other.mkdir()
    for k in range(1, STEPS + 1):
        _jpeg(other / "scan_frames" / f"step_num{k}.jpg", 50 + k)
    for sub in ("camera_calib_images", "laser_calib_images", "table_frames"):
        for f in (source / sub).iterdir():
            (other / sub).mkdir(exist_ok=True)
            (other / sub / f.name).write_bytes(f.read_bytes())
    capsys.readouterr()
    assert "already holds a session imported from" in _error(capsys, _import(other, out, calibration_file))
