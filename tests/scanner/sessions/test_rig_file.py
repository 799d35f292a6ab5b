"""Rig files: TOML to typed sections, clear errors, every example parses; the sim examples run small."""

import dataclasses
from pathlib import Path

import pytest

from calibration.errors import ScannerError
from scanner.sessions import rig_file
from scanner.sessions.folder import Session
from scanner.sessions.rig_file import BACKENDS, build_rig, load_rig_file, parse_rig_file
from scanner.sessions.start import start_scan
from tests.paths import EXAMPLES

SIM_RIG = """
[camera]
backend = "sim"
[projector]
backend = "sim"
[turntable]
backend = "sim"
"""


def parse(text, tmp_path=Path("/x")):
    return parse_rig_file(text, path=tmp_path / "rig.toml")


@pytest.mark.parametrize("name", ["ciclop", "fabscan", "camera-projector", "oak-d-pro", "sim-horus", "sim"])
def test_every_example_parses_and_validates(name):
    rig = load_rig_file(EXAMPLES / f"{name}.toml")
    assert rig.camera.backend in BACKENDS["camera"]
    assert rig.scan.plan().angles_deg and rig.name
    for dev in rig.devices():
        assert dev.backend in BACKENDS[dev.role]
    if rig.calibration is not None:
        assert rig.calibration.parent == EXAMPLES
    if rig.laser is not None and rig.turntable is not None:
        assert rig.laser.port == rig.turntable.port      # one board drives both


def test_sections_become_typed_values(tmp_path):
    rig = parse('calibration = "cal/rig.json"\n' + SIM_RIG + """
[scan]
angles_deg = [0, 90, 180]
exposures_s = [0.01, 0.02]
working_radius_m = 0.1
[scan.options]
subpixel = false
[faults]
on_fault = "stop"
retries = 5
[sim]
object = "objects/thing.ply"
camera_width = 96
[sim.options]
backlash_deg = 0.0
""", tmp_path)
    assert rig.calibration == (tmp_path / "cal" / "rig.json").resolve()
    assert rig.scan.plan().angles_deg == (0.0, 90.0, 180.0) and rig.scan.plan().exposures_s == (0.01, 0.02)
    assert rig.scan.plan(views=4).angles_deg == (0.0, 90.0, 180.0, 270.0)
    assert rig.faults.on_fault == "stop" and rig.faults.retries == 5
    assert rig.sim.object == (tmp_path / "objects" / "thing.ply").resolve() and rig.sim.camera_width == 96
    assert dict(rig.sim.options) == {"backlash_deg": 0.0} and dict(rig.scan.options) == {"subpixel": False}


@pytest.mark.parametrize("text, match", [
    ("colour = 1\n" + SIM_RIG, r"unknown key\(s\) colour.*valid keys: name, description, calibration"),
    ("[camera]\nbackend = 'webcam'\n", r"\[camera\].*backend 'webcam' is not one of opencv, oak, sim"),
    ("[projector]\nbackend = 'sim'\n", r"no \[camera\] section"),
    (SIM_RIG.replace('[camera]\nbackend = "sim"', '[camera]\nbackend = "sim"\nexposure_s = 0.1'),
     r"sim camera takes no settings \(exposure_s\)"),
    ("[camera]\nbackend = 'opencv'\nresolution = 3\n", r"unknown key\(s\) resolution in \[camera\] \(opencv\).*source"),
    (SIM_RIG + "[scan]\nmethod = 'moire'\n", r"unknown scan method 'moire'"),
    (SIM_RIG + "[scan]\nviews = 'many'\n", r"views='many'.*not a valid int"),
    (SIM_RIG + "[scan.options]\nstripes = 3\n", r"unknown option\(s\) stripes for method 'gray'"),
    (SIM_RIG + "[faults]\nretry = 3\n", r"unknown option\(s\) retry for \[faults\].*retries"),
    (SIM_RIG + "[sim]\nfoo = 1\n", r"unknown option\(s\) foo for \[sim\]"),
    ("[camera\n", r"not valid TOML"),
])
def test_mistakes_name_the_key_and_the_valid_ones(text, match):
    with pytest.raises(ScannerError, match=match):
        parse(text)


def test_unknown_sim_option_and_missing_calibration_fail_when_built(tmp_path):
    with pytest.raises(ScannerError, match="unknown option.*warp.*valid options"):
        build_rig(parse(SIM_RIG + "[sim.options]\nwarp = 1\n", tmp_path))
    with pytest.raises(ScannerError, match="does not exist"):
        build_rig(parse('calibration = "none.json"\n' + SIM_RIG, tmp_path))


def test_a_turntable_and_laser_on_one_port_share_one_board(monkeypatch):
    made = []

    class FakeBoard:
        def __init__(self, port=None, **settings):
            made.append((port, settings))
            self.turntable, self.laser = f"turntable@{port}", f"laser@{port}"

    monkeypatch.setattr(rig_file, "_import", lambda target: FakeBoard)
    monkeypatch.setattr(rig_file, "_driver_parameters", lambda target: None)
    text = """
[camera]
backend = "opencv"
[turntable]
backend = "horus"
port = "/dev/ttyUSB0"
speed_deg_s = 100
[laser]
backend = "horus"
port = "/dev/ttyUSB0"
"""
    rig = build_rig(parse(text))
    assert [p for p, _ in made if p] == ["/dev/ttyUSB0"]        # the camera is made by the fake too
    assert rig.turntable == "turntable@/dev/ttyUSB0" and rig.laser == "laser@/dev/ttyUSB0"
    made.clear()
    build_rig(parse(text.replace('port = "/dev/ttyUSB0"\n\n', 'port = "/dev/ttyUSB1"\n\n')
                    .replace('[laser]\nbackend = "horus"\nport = "/dev/ttyUSB0"',
                             '[laser]\nbackend = "horus"\nport = "/dev/ttyUSB1"')))
    assert sorted(p for p, _ in made if p) == ["/dev/ttyUSB0", "/dev/ttyUSB1"]


def _small(example: str, tmp_path: Path, *, views: int = 3) -> Path:
    text = (EXAMPLES / example).read_text().replace("camera_width = 640", "camera_width = 96")
    assert "camera_width = 96" in text
    path = tmp_path / example
    path.write_text(text.replace("views = 16", f"views = {views}"))
    return path


def test_sim_example_runs_small(tmp_path):
    outcome = start_scan(_small("sim.toml", tmp_path), tmp_path / "S", progress=False)
    assert outcome.summary.captured == [0, 1, 2]
    session = Session(tmp_path / "S")
    assert session.validate() == [] and session.manifest.camera_size[0] == 96


def test_sim_horus_example_runs_small(tmp_path):
    outcome = start_scan(_small("sim-horus.toml", tmp_path), tmp_path / "S", progress=False)
    session = outcome.session
    assert outcome.summary.captured == [0, 1, 2] and session.validate() == []
    assert session.manifest.devices["turntable"]["backend"] == "horus"
    # The board's own step count: within half a step (360/3200 deg) of the plan.
    assert [session.read_record(i).angle_deg for i in range(3)] == pytest.approx([0.0, 120.0, 240.0], abs=0.057)


def test_rig_file_objects_are_frozen():
    rig = parse(SIM_RIG)
    with pytest.raises(dataclasses.FrozenInstanceError):
        rig.camera = None


@pytest.mark.parametrize("name, drivers", [
    ("ciclop.toml", {"camera": "OpenCVCamera", "turntable": "BoardTurntable", "laser": "BoardLaser"}),
    ("fabscan.toml", {"camera": "OpenCVCamera", "turntable": "BoardTurntable", "laser": "BoardLaser"}),
    ("camera-projector.toml", {"camera": "OpenCVCamera", "projector": "WindowProjector",
                               "turntable": "BoardTurntable"}),
    ("oak-d-pro.toml", {"camera": "OakCamera", "projector": "WindowProjector", "turntable": "BoardTurntable"}),
])
def test_real_hardware_examples_build_their_drivers(name, drivers):
    """Each example's settings are accepted by its drivers' constructors (nothing is opened, no hardware)."""
    rig_file = load_rig_file(EXAMPLES / name)
    rig = build_rig(dataclasses.replace(rig_file, calibration=None))     # its calibration file is the user's
    for role, cls in drivers.items():
        assert type(getattr(rig, role)).__name__ == cls
    assert not any(d.is_open for d in rig.devices())
    if rig.laser is not None:                        # turntable and lasers share one serial board
        assert rig.laser.board is rig.turntable.board
