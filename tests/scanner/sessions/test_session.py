"""Sessions on disk: the manifest, frames and station records; resume, corruption, refused settings."""

import json
from pathlib import Path

import numpy as np
import pytest
import tifffile

from calibration.errors import ScannerError
from scanner.sessions.folder import Session
from scanner.sessions.reconstruct import reconstruct_session
from scanner.sessions.start import resume_scan, start_scan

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
camera_width = 96
seed = 2
{extra}
"""


def write_rig(tmp_path: Path, *, views: int = 3, extra: str = "") -> Path:
    path = tmp_path / "rig.toml"
    path.write_text(RIG.format(views=views, extra=extra))
    return path


@pytest.fixture(scope="module")
def captured(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("session")
    outcome = start_scan(write_rig(tmp), tmp / "S", progress=False)
    return tmp, outcome


def mtimes(folder: Path) -> dict:
    return {p: p.stat().st_mtime_ns for p in sorted(folder.rglob("*")) if p.is_file()}


def test_manifest_describes_the_scan(captured):
    tmp, _outcome = captured
    m = json.loads((tmp / "S" / "session.json").read_text())
    assert m["format"] == "scanner-session" and m["version"] == 2 and m["frame_format"] == "tiff-zstd"
    assert m["method"] == "gray" and m["method_options"] == {"rows": True}
    assert m["plan"]["angles_deg"] == [0.0, 120.0, 240.0] and len(m["stations"]) == 3
    assert m["rig_text"] == (tmp / "rig.toml").read_text() == (tmp / "S" / "rig.toml").read_text()
    assert m["software"]["scanner"] and m["devices"]["camera"]["backend"] == "sim"
    assert m["devices"]["camera"]["resolution"][0] == 96 and m["projector_size"] == [1024, 768]
    assert (tmp / "S" / "calibration.json").exists()


def test_station_records_reference_checksummed_lossless_frames(captured):
    _tmp, outcome = captured
    session = outcome.session
    assert session.validate() == []
    for st in session.stations:
        rec = session.read_record(st.index)
        assert [f.name for f in rec.frames] == [f.name for f in st.frames]
        assert rec.run == outcome.summary.run and rec.angle_deg == pytest.approx(st.angle_deg)
        seqs = [f.sequence for f in rec.frames]
        assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))       # consecutive: nothing dropped
        f = rec.frames[0]
        img = tifffile.imread(session.station_dir(st.index) / f.file)      # Zstandard TIFF
        assert f.file.endswith(".tif") and img.dtype == np.uint8 and list(img.shape) == list(f.shape) and f.pattern == "white"
    frames = session.load_frames(1, ["white", "black"])
    assert frames.shape[0] == 2 and frames[0].mean() > frames[1].mean()


def test_resuming_a_complete_session_captures_nothing(captured):
    tmp, _outcome = captured
    before = mtimes(tmp / "S" / "frames")
    again = resume_scan(tmp / "S", progress=False)
    assert again.summary.captured == [] and again.summary.skipped == [0, 1, 2]
    assert mtimes(tmp / "S" / "frames") == before


def test_damaged_or_incomplete_stations_are_captured_again_and_others_kept(tmp_path):
    first = start_scan(write_rig(tmp_path, views=4), tmp_path / "S", progress=False)
    session = first.session
    (session.record_path(1)).unlink()                               # killed before the record was written
    rec2 = session.read_record(2)
    (session.station_dir(2) / rec2.frames[5].file).write_bytes(b"half a file")   # a damaged frame
    keep = {i: mtimes(session.station_dir(i)) for i in (0, 3)}
    assert session.validate() == ["station 2: " + f"{rec2.frames[5].file} is changed"]
    second = resume_scan(tmp_path / "S", progress=False)
    assert second.summary.captured == [1, 2] and second.summary.skipped == [0, 3]
    assert {i: mtimes(session.station_dir(i)) for i in (0, 3)} == keep
    assert session.validate() == []
    # The recaptured frames are the same images (the simulator's frames are reproducible).
    assert session.read_record(2).frames[5].sha256 == rec2.frames[5].sha256


def test_other_settings_are_refused(captured, tmp_path):
    tmp, _ = captured
    with pytest.raises(ScannerError, match="planned with 3 views, not 5"):
        resume_scan(tmp / "S", views=5, progress=False)
    with pytest.raises(ScannerError, match="method 'gray', not 'laser'"):
        resume_scan(tmp / "S", method="laser", progress=False)
    with pytest.raises(ScannerError, match="already holds a session.*--resume"):
        start_scan(write_rig(tmp_path), tmp / "S", progress=False)
    with pytest.raises(ScannerError, match="not a scan session.*scanner scan --rig"):
        Session(tmp_path)
    (tmp_path / "junk.txt").write_text("x")
    with pytest.raises(ScannerError, match="not empty"):
        start_scan(write_rig(tmp_path), tmp_path, progress=False)


def test_a_changed_calibration_is_refused(tmp_path):
    start_scan(write_rig(tmp_path), tmp_path / "S", progress=False)
    cal = tmp_path / "S" / "calibration.json"
    cal.write_text(cal.read_text().replace("simulated-truth", "edited"))
    with pytest.raises(ScannerError, match="calibration.json is missing or was changed"):
        Session(tmp_path / "S")


def test_sixteen_bit_frames_stay_sixteen_bit(tmp_path):
    rig = write_rig(tmp_path, extra="[sim.options]\nbit_depth = 16\n")
    outcome = start_scan(rig, tmp_path / "S", progress=False)
    rec = outcome.session.read_record(0)
    img = tifffile.imread(outcome.session.station_dir(0) / rec.frames[0].file)
    assert img.dtype == np.uint16 and rec.frames[0].dtype == "uint16" and img.max() > 255
    result = reconstruct_session(outcome.session, progress=False)
    assert sum(s.count for s in result.scans) > 0


def test_reconstruct_reruns_any_stage_and_refuses_capture_options(captured, tmp_path):
    tmp, outcome = captured
    full = reconstruct_session(outcome.session, progress=False)
    assert (tmp / "S" / "scans" / "index.json").exists() and (tmp / "S" / "poses.json").exists()
    from_mesh = reconstruct_session(outcome.session, from_stage="mesh", mesh_path=tmp_path / "m.ply",
                                    progress=False)
    key = lambda v: v[np.lexsort(v.T)]
    assert np.array_equal(key(full.vertices), key(from_mesh.vertices))
    strict = reconstruct_session(outcome.session, method_options={"min_modulation": "60"},
                                 mesh_path=tmp_path / "strict.ply", progress=False)
    assert 0 < sum(s.count for s in strict.scans) < sum(s.count for s in full.scans)
    with pytest.raises(ScannerError, match="option rows.*decides what was captured"):
        reconstruct_session(outcome.session, method_options={"rows": "false"}, progress=False)
    with pytest.raises(ScannerError, match="changes the range scans"):
        reconstruct_session(outcome.session, method_options={"subpixel": "false"}, from_stage="poses")


def test_frames_after_a_pattern_change_are_discarded_when_asked(tmp_path):
    rig = write_rig(tmp_path, extra="[faults]\nsettle_frames = 2\n")
    session = start_scan(rig, tmp_path / "S", progress=False).session
    rec = session.read_record(0)
    assert [f.discarded for f in rec.frames] == [2] * len(rec.frames)
    seqs = [f.sequence for f in rec.frames]
    assert np.all(np.diff(seqs) == 3)           # two frames thrown away before each stored one
    assert session.validate() == []


def _as_png_session(src: Path, dst: Path) -> None:
    """``src`` as a session made before Zstandard TIFF frames: PNG files, format version 1."""
    import shutil

    from scanner.io.frames import decode_frame, write_frame
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("scans", "poses.json", "mesh.ply", "*.json.tmp"))
    manifest = json.loads((dst / "session.json").read_text())
    manifest["version"] = 1
    del manifest["frame_format"]
    (dst / "session.json").write_text(json.dumps(manifest))
    for record_path in sorted(dst.glob("frames/station_*/station.json")):
        record = json.loads(record_path.read_text())
        for f in record["frames"]:
            old = record_path.parent / f["file"]
            f["file"] = old.with_suffix(".png").name
            f["sha256"] = write_frame(record_path.parent / f["file"], decode_frame(old.read_bytes(), old.name))
            old.unlink()
        record_path.write_text(json.dumps(record))


def test_sessions_with_png_frames_stay_readable_and_resumable(captured, tmp_path):
    tmp, outcome = captured
    _as_png_session(tmp / "S", tmp_path / "P")
    old = Session(tmp_path / "P")
    assert old.manifest.frame_format == "png" and old.validate() == []
    names = [f.name for f in outcome.session.stations[1].frames]
    assert np.array_equal(old.load_frames(1, names), outcome.session.load_frames(1, names))
    old.record_path(2).unlink()                           # a station to capture again: as PNG, like the rest
    resume_scan(tmp_path / "P", progress=False)
    assert {p.suffix for p in (tmp_path / "P" / "frames").rglob("0*_*")} == {".png"}
    assert old.validate() == [] and old.completed_indices() == [0, 1, 2]
    assert sum(s.count for s in reconstruct_session(old, progress=False).scans) > 0


def test_timing_section_gives_the_capture_time_of_a_station(tmp_path):
    from scanner.sessions.rig_file import TimingSection, load_rig_file, rig_timing

    default = load_rig_file(write_rig(tmp_path))
    assert rig_timing(default, {"timing": {"projector_rate_hz": 30.0}}).projector_rate_hz == 30.0   # the rig's own
    assert TimingSection().station_s(42, 22.5) == pytest.approx(42 / 60 + 2 / 60 + 0.75 + 0.2)
    fast = load_rig_file(write_rig(tmp_path, extra="[timing]\nprojector_rate_hz = 120\nturntable_settle_s = 0\n"))
    assert rig_timing(fast, {"timing": {"projector_rate_hz": 30.0}}).station_s(42, 22.5) == \
        pytest.approx(42 / 120 + 2 / 60 + 0.75)
    with pytest.raises(ScannerError, match="projector_rate_hz must be positive"):
        load_rig_file(write_rig(tmp_path, extra="[timing]\nprojector_rate_hz = 0\n"))
