"""A missing or wrong optional library disables only its backend, with one line saying how to install it."""

from __future__ import annotations

import sys
import types
from argparse import Namespace

import pytest

from calibration.errors import ScannerError
from drivers.discovery import BackendUnavailable, DeviceInfo, displays, list_devices, oak_devices
from drivers.errors import DeviceError
from drivers.oak.camera import OakCamera, import_depthai
from scanner.cli import main
from scanner.commands import devices as devices_command
from scanner.sessions.rig_file import build_rig, load_rig_file

OAK_RIG = """
[camera]
backend = "oak"
socket = "CAM_B"
[turntable]
backend = "sim"
[scan]
method = "laser"
[sim]
camera_width = 64
"""
WINDOW_RIG = """
[camera]
backend = "sim"
[projector]
backend = "window"
display = 0
[turntable]
backend = "sim"
[sim]
camera_width = 64
"""


@pytest.fixture
def no_depthai(monkeypatch):
    monkeypatch.setitem(sys.modules, "depthai", None)          # 'import depthai' fails


@pytest.fixture
def depthai_v2(monkeypatch):
    monkeypatch.setitem(sys.modules, "depthai", types.SimpleNamespace(__version__="2.24.0.0"))


def test_depthai_3_is_what_the_pin_and_the_code_agree_on():
    import tomllib

    from tests.paths import ROOT
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    assert "depthai>=3,<4" in deps


def test_a_v2_depthai_gets_a_clear_message(depthai_v2):
    with pytest.raises(DeviceError, match=r"uses the depthai 3 API, but depthai 2\.24\.0\.0 is installed; "
                                          r"pip install 'depthai>=3,<4'"):
        import_depthai()
    with pytest.raises(DeviceError, match="depthai 3 API"):
        OakCamera().open()


def test_a_missing_depthai_says_how_to_install_it(no_depthai):
    with pytest.raises(DeviceError, match=r"needs depthai 3, which cannot be imported .*pip install 'depthai>=3,<4'"):
        import_depthai()
    with pytest.raises(BackendUnavailable, match="OAK devices are not listed"):
        oak_devices()


@pytest.mark.parametrize("fixture", ["no_depthai", "depthai_v2"])
def test_scanner_devices_lists_the_rest_and_says_how_to_install_depthai(fixture, request, capsys):
    request.getfixturevalue(fixture)
    serial = lambda: [DeviceInfo("serial", "serial", "/dev/ttyUSB0", "FTDI")]   # noqa: E731
    assert devices_command.run(Namespace(json=False), sources=[oak_devices, serial]) == 0
    out = capsys.readouterr().out.splitlines()
    assert any("/dev/ttyUSB0" in line for line in out)                        # the other backends still listed
    notes = [line for line in out if line.startswith("note: ")]
    assert len(notes) == 1 and "pip install 'depthai>=3,<4'" in notes[0]


def test_displays_without_pygame_or_a_display_are_a_note(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)
    with pytest.raises(BackendUnavailable, match=r"pip install 'scanner\[projector\]'"):
        displays(environ={})
    notes = []
    assert list_devices(sources=[lambda: displays(environ={})], notes=notes) == []
    assert len(notes) == 1


@pytest.mark.parametrize("rig, missing, hint", [
    (OAK_RIG, "depthai", r"\[camera\] of rig.toml: the oak backend is not available here: .*pip install 'depthai>=3,<4'"),
    (WINDOW_RIG, "pygame", r"\[projector\] of rig.toml: the window backend is not available here: "
                           r".*pip install 'scanner\[projector\]'"),
])
def test_a_rig_file_naming_an_unavailable_backend_fails_in_one_line(tmp_path, monkeypatch, capsys, rig, missing, hint):
    monkeypatch.setitem(sys.modules, missing, None)
    path = tmp_path / "rig.toml"
    path.write_text(rig)
    rig_file = load_rig_file(path)                  # the file itself is fine: sessions reconstruct without it
    with pytest.raises(ScannerError, match=hint):
        build_rig(rig_file)
    assert main(["scan", "--rig", str(path), "--out", str(tmp_path / "S"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0] and missing in err[0]
    assert not (tmp_path / "S").exists()
