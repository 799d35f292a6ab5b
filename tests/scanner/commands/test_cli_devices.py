"""``scanner devices``: a table or JSON of what is connected."""

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from drivers.discovery import DeviceInfo
from scanner.commands import devices
from tests.paths import ROOT

FOUND = [DeviceInfo("camera", "uvc", "/dev/video0", "HD Pro Webcam C920"),
         DeviceInfo("serial", "serial", "/dev/ttyUSB0", "USB 1A86:7523, likely scanner controller: CH340"),
         DeviceInfo("display", "display", "1", "1280x800")]


def test_table_has_a_header_and_aligned_columns(capsys):
    assert devices.run(argparse.Namespace(json=False), sources=[lambda: FOUND]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == ["KIND", "BACKEND", "ID", "DESCRIPTION"]
    assert len(lines) == 4
    col = lines[0].index("ID")
    assert [ln[col:].split()[0] for ln in lines[1:]] == ["/dev/video0", "/dev/ttyUSB0", "1"]
    assert lines[2].endswith("likely scanner controller: CH340")


def test_json_lists_every_field(capsys):
    devices.run(argparse.Namespace(json=True), sources=[lambda: FOUND])
    data = json.loads(capsys.readouterr().out)
    assert data[1] == {"kind": "serial", "backend": "serial", "id": "/dev/ttyUSB0",
                       "description": "USB 1A86:7523, likely scanner controller: CH340"}
    assert len(data) == 3


def test_nothing_found_says_what_to_check(capsys):
    devices.run(argparse.Namespace(json=False), sources=[])
    assert "no devices found" in capsys.readouterr().out


def test_the_command_runs_on_this_machine():
    env = dict(os.environ, PYTHONPATH=str(ROOT), SDL_VIDEODRIVER="dummy")
    r = subprocess.run([sys.executable, "-m", "scanner.cli", "devices", "--json"], check=False,
                       capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stderr
    listed = json.loads(r.stdout)
    assert all(set(d) == {"kind", "backend", "id", "description"} for d in listed)
    cameras = sorted(str(p) for p in Path("/dev").glob("video[0-9]*"))
    assert sorted(d["id"] for d in listed if d["backend"] == "uvc") == cameras
