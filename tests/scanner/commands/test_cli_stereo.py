"""``scanner stereo``: a PFM and a preview, or a PLY range scan; each bad input one clear line."""

import numpy as np
import pytest

from calibration.camera_model import CameraModel
from calibration.rig_calibration import RigCalibration, StereoPair
from scanner.cli import main
from scanner.io.images import write_png
from scanner.io.pfm import read_pfm
from scanner.io.ply import read_ply
from tests.scanner.stereo.synth import slanted_scene

PAIR = slanted_scene((120, 160), seed=4)


@pytest.fixture
def pair(tmp_path):
    write_png(tmp_path / "l.png", PAIR.left)
    write_png(tmp_path / "r.png", PAIR.right)
    return tmp_path / "l.png", tmp_path / "r.png"


def _error(capsys, *args):
    assert main(list(args)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("scanner: error:"), err
    return err[0]


def test_a_pair_gives_a_middlebury_pfm_a_preview_and_one_line(pair, tmp_path, capsys):
    out = tmp_path / "d.pfm"
    assert main(["stereo", str(pair[0]), str(pair[1]), "--max-disp", str(PAIR.max_disp), "--out", str(out)]) == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith("sgm: matched ") and "% of 160x120 pixels" in line and " s " in line
    disp = read_pfm(out)
    err = np.abs(disp - PAIR.disparity)[~PAIR.occluded]
    assert np.mean(err <= 1) > 0.98
    assert (tmp_path / "d.png").exists()
    assert main(["stereo", str(pair[0]), str(pair[1]), "--max-disp", "32", "--out", str(out), "--method", "block",
                 "--option", "cost=census", "--option", "window=7x7"]) == 0
    assert "block: matched" in capsys.readouterr().out


def test_with_a_calibration_it_writes_a_range_scan_in_metres(pair, tmp_path, capsys):
    # Two ideal parallel cameras 0.1 m apart: depth = f B / d.
    k = np.array([[200.0, 0, 80], [0, 200.0, 60], [0, 0, 1]])
    cam = CameraModel(160, 120, k, np.zeros(5))
    right_from_camera = np.eye(4)
    right_from_camera[0, 3] = -0.1
    RigCalibration(camera=cam, stereo=StereoPair(cam, right_from_camera)).save(tmp_path / "rig.json")
    out = tmp_path / "scan.ply"
    assert main(["stereo", str(pair[0]), str(pair[1]), "--max-disp", str(PAIR.max_disp), "--out", str(out),
                 "--calibration", str(tmp_path / "rig.json")]) == 0
    ply = read_ply(out)
    assert len(ply.vertices) > 0.8 * 160 * 120 * (1 - PAIR.occluded.mean())
    z = ply.vertices[:, 2]
    # Disparities 6..26 px: depths 200 * 0.1 / d = 0.77..3.3 m.
    assert 0.7 < np.percentile(z, 1) and np.percentile(z, 99) < 3.5


def test_bad_inputs(pair, tmp_path, capsys):
    left, right = pair
    write_png(tmp_path / "small.png", PAIR.right[:, :150])
    assert "a stereo pair has one size" in _error(capsys, "stereo", str(left), str(tmp_path / "small.png"),
                                                  "--max-disp", "32", "--out", str(tmp_path / "d.pfm"))
    # Not rectified: the right image moved down by 4 px (matching features 4 px apart vertically).
    write_png(tmp_path / "down.png", np.roll(PAIR.right, 4, axis=0))
    msg = _error(capsys, "stereo", str(left), str(tmp_path / "down.png"), "--max-disp", "32",
                 "--out", str(tmp_path / "d.pfm"))
    assert "not rectified" in msg and "4.0 px" in msg
    assert "out of range" in _error(capsys, "stereo", str(left), str(right), "--max-disp", "400",
                                    "--out", str(tmp_path / "d.pfm"))
    assert "must exceed --min-disp" in _error(capsys, "stereo", str(left), str(right), "--max-disp", "4",
                                              "--min-disp", "4", "--out", str(tmp_path / "d.pfm"))
    assert ".pfm" in _error(capsys, "stereo", str(left), str(right), "--max-disp", "32", "--out", str(tmp_path / "d.tif"))
    assert "--calibration" in _error(capsys, "stereo", str(left), str(right), "--max-disp", "32",
                                     "--out", str(tmp_path / "d.ply"))
    assert "does not exist" in _error(capsys, "stereo", str(tmp_path / "nope.png"), str(right), "--max-disp", "32",
                                      "--out", str(tmp_path / "d.pfm"))
    assert "unknown option" in _error(capsys, "stereo", str(left), str(right), "--max-disp", "32",
                                      "--out", str(tmp_path / "d.pfm"), "--option", "p3=1")
