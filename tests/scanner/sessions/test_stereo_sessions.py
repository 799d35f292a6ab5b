"""Stereo scan sessions: both cameras' frames captured and recorded, range scans from the stereo pair."""

import json

import numpy as np
import pytest

from calibration.errors import ScannerError
from scanner.sessions.reconstruct import reconstruct_session
from scanner.sessions.start import start_scan

RIG = """
[camera]
backend = "sim"
[right_camera]
backend = "sim"
[projector]
backend = "sim"
[turntable]
backend = "sim"
[scan]
method = "{method}"
views = 3
[sim]
camera_width = 240
seed = 1
[sim.options]
stereo = {stereo}
"""


def _rig(tmp_path, method, stereo="true"):
    path = tmp_path / "rig.toml"
    path.write_text(RIG.format(method=method, stereo=stereo))
    return path


def test_a_stereo_method_needs_the_second_camera(tmp_path):
    with pytest.raises(ScannerError, match="stereo = true"):
        start_scan(_rig(tmp_path, "active-stereo", stereo="false"), tmp_path / "S", progress=False)


@pytest.mark.slow
def test_an_active_stereo_session_captures_both_cameras_and_reconstructs(tmp_path):
    outcome = start_scan(_rig(tmp_path, "active-stereo"), tmp_path / "S", progress=False)
    manifest = json.loads((tmp_path / "S" / "session.json").read_text())
    frames = manifest["stations"][0]["frames"]
    assert [(f["name"], f["camera"]) for f in frames] == [("speckle_left", "camera"), ("speckle_right", "right")]
    assert manifest["devices"]["right_camera"]["backend"] == "sim"
    record = json.loads((tmp_path / "S" / "frames" / "station_000" / "station.json").read_text())
    assert [f["file"] for f in record["frames"]] == ["000_speckle_left.tif", "001_speckle_right.tif"]
    left, right = outcome.session.load_frames(0, ["speckle_left", "speckle_right"])
    assert left.shape == right.shape and not np.array_equal(left, right)
    result = reconstruct_session(outcome.session, progress=False)
    assert len(result.scans) == 3 and all(s.count > 1000 for s in result.scans)
    assert len(result.triangles) > 1000
