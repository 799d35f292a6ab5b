"""Faults during capture: each is detected, retried or stopped as configured, and leaves a resumable session.

The devices are the simulated ones, wrapped by test-only cameras and turntables that fail on the
k-th call; the serial faults go through the real Horus driver and the emulated Horus firmware.
"""

import re
from pathlib import Path

import pytest

from drivers.camera import Camera
from drivers.errors import DeviceError, DeviceTimeoutError
from drivers.frame import Frame
from drivers.turntable import Turntable
from scanner.cli import main
from scanner.decoding.graycode import gray_code_sequence
from scanner.sessions import start as scan_session
from scanner.sessions.capture import CaptureFault
from scanner.sessions.folder import Session
from scanner.sessions.rig_file import build_rig, load_rig_file
from scanner.sessions.start import resume_scan, start_scan

RIG = """
[camera]
backend = "sim"
[projector]
backend = "sim"
[turntable]
backend = "{turntable}"
{port}
[scan]
views = 3
[scan.options]
rows = false
[faults]
on_fault = "{on_fault}"
retries = 2
retry_wait_s = 0
[sim]
camera_width = 64
seed = 5
"""
FRAMES_PER_STATION = len(gray_code_sequence(1024, 768, rows=False))   # the sim projector's columns only


def write_rig(tmp_path: Path, *, on_fault: str = "retry", turntable: str = "sim", port: str = "") -> Path:
    tmp_path.mkdir(exist_ok=True)
    path = tmp_path / "rig.toml"
    path.write_text(RIG.format(on_fault=on_fault, turntable=turntable, port=port))
    return path


class FlakyCamera(Camera):
    """Wraps a camera; ``faults`` maps a capture call number (from 1) to what goes wrong then.

    ``timeout``: no frame in time (once); ``disconnect``: gone from then on; ``skip``: the
    counter jumps (frames dropped); ``stale``: the previous frame again; ``stale_forever``.
    """

    def __init__(self, inner: Camera, faults: dict[int, str]) -> None:
        super().__init__("flaky camera", exposure_s=inner.exposure_s, gain=inner.gain)
        self.inner, self.faults, self.calls, self.offset, self.last, self.gone = inner, faults, 0, 0, None, False
        self.stuck = False

    def _open(self):
        self.inner.open()

    def _close(self):
        self.inner.close()

    def _resolution(self):
        return self.inner.resolution

    def _set_exposure(self, exposure_s):
        self.inner.exposure_s = exposure_s

    def _capture(self, timeout_s):
        self.calls += 1
        kind = self.faults.get(self.calls)
        if kind == "disconnect":
            self.gone = True
        if self.gone:
            raise DeviceError("flaky camera: the camera is gone (USB disconnect); reconnect it and resume")
        if kind == "timeout":
            raise DeviceTimeoutError(f"flaky camera: no frame within {timeout_s} s")
        if kind == "stale_forever":
            self.stuck = True
        if (kind == "stale" or self.stuck) and self.last is not None:
            return self.last
        f = self.inner.capture(timeout_s=timeout_s)
        if kind == "skip":
            self.offset += 3
        self.last = Frame(f.image, f.timestamp_s, f.sequence + self.offset, f.exposure_s, f.gain)
        return self.last


class FlakyTurntable(Turntable):
    """Wraps a turntable; ``faults`` maps a move number (from 1) to ``timeout`` (once), ``unplug``
    (the serial line is gone from then on) or ``stall`` (the platform does not move, once)."""

    def __init__(self, inner: Turntable, faults: dict[int, str]) -> None:
        super().__init__("flaky turntable")
        self.inner, self.faults, self.moves, self.unplugged = inner, faults, 0, False
        self.reported = 0.0

    def _open(self):
        self.inner.open()

    def _close(self):
        self.inner.close()

    def _set_motor(self, enabled):
        self.inner.set_motor(enabled)

    def _home(self):
        self.inner.home()

    def _position_deg(self):
        return self.reported

    def _rotate_to(self, angle_deg):
        self.moves += 1
        kind = self.faults.get(self.moves)
        self.unplugged = self.unplugged or kind == "unplug"
        if self.unplugged:
            raise DeviceError("flaky turntable: serial port /dev/ttyUSB0 disconnected; plug it in and resume")
        if kind == "timeout":
            raise DeviceTimeoutError("flaky turntable: no 'ok' within 2 s")
        if kind == "stall":
            return
        self.inner.rotate_to(angle_deg)
        self.reported = self.inner.position_deg


def flaky_rig(rig_path: Path, *, camera: dict | None = None, turntable: dict | None = None):
    rig = build_rig(load_rig_file(rig_path))
    rig.camera = FlakyCamera(rig.camera, camera or {})
    rig.turntable = FlakyTurntable(rig.turntable, turntable or {})
    return rig


def assert_intact(path: Path) -> Session:
    """Every file a station record references exists and matches its checksum."""
    session = Session(path)
    assert session.validate() == []
    return session


@pytest.mark.parametrize("kind, event", [("timeout", "camera capture: flaky camera: no frame"),
                                         ("skip", "dropped frames (number jumped"),
                                         ("stale", "a stale frame (number")])
def test_recoverable_camera_faults_are_recaptured_and_recorded(tmp_path, kind, event):
    call = FRAMES_PER_STATION + 7                  # station 1, frame 7
    out = start_scan(write_rig(tmp_path), tmp_path / "S", progress=False,
                     rig=flaky_rig(tmp_path / "rig.toml", camera={call: kind}))
    session = assert_intact(tmp_path / "S")
    assert out.summary.captured == [0, 1, 2]
    rec = session.read_record(1)
    assert len(rec.events) == 1 and event in rec.events[0] and session.read_record(0).events == ()
    stored = [f.sequence for f in rec.frames]
    assert len(set(stored)) == len(stored) and stored == sorted(stored)   # no frame stored twice


def test_a_camera_stuck_on_one_frame_stops_and_the_session_resumes(tmp_path):
    rig_path = write_rig(tmp_path)
    with pytest.raises(CaptureFault, match=r"station 1 frame .*keeps delivering a stale frame .*\(3 attempts\)"):
        start_scan(rig_path, tmp_path / "S", progress=False,
                   rig=flaky_rig(rig_path, camera={FRAMES_PER_STATION + 3: "stale_forever"}))
    session = assert_intact(tmp_path / "S")
    assert session.completed_indices() == [0]
    first_run = session.read_record(0).run
    out = resume_scan(tmp_path / "S", progress=False)
    assert out.summary.skipped == [0] and out.summary.captured == [1, 2]
    assert session.read_record(0).run == first_run != session.read_record(1).run
    assert_intact(tmp_path / "S")


@pytest.mark.parametrize("on_fault, match", [
    ("retry", r"station 2: camera capture failed \(3 attempts\): flaky camera: the camera is gone"),
    ("stop", r"station 2: camera capture failed: flaky camera: the camera is gone")])
def test_camera_disconnect_stops_as_configured(tmp_path, on_fault, match):
    rig_path = write_rig(tmp_path, on_fault=on_fault)
    rig = flaky_rig(rig_path, camera={2 * FRAMES_PER_STATION + 5: "disconnect"})
    with pytest.raises(CaptureFault, match=match):
        start_scan(rig_path, tmp_path / "S", progress=False, rig=rig)
    attempts = rig.camera.calls - (2 * FRAMES_PER_STATION + 4)
    assert attempts == (3 if on_fault == "retry" else 1)
    assert assert_intact(tmp_path / "S").completed_indices() == [0, 1]


def test_frame_timeout_with_stop_policy_stops_at_once(tmp_path):
    rig_path = write_rig(tmp_path, on_fault="stop")
    with pytest.raises(CaptureFault, match="station 0: camera capture failed: flaky camera: no frame within"):
        start_scan(rig_path, tmp_path / "S", progress=False, rig=flaky_rig(rig_path, camera={3: "timeout"}))
    assert assert_intact(tmp_path / "S").completed_indices() == []


@pytest.mark.parametrize("kind, match, done", [
    ("timeout", None, [0, 1, 2]),
    ("unplug", (r"station 2: turntable move to 240 deg failed \(3 attempts\): .*serial port /dev/ttyUSB0 "
               r"disconnected"), [0, 1]),
    ("stall", None, [0, 1, 2])])
def test_turntable_faults(tmp_path, kind, match, done):
    rig_path = write_rig(tmp_path)
    rig = flaky_rig(rig_path, turntable={3: kind})
    if match is None:
        out = start_scan(rig_path, tmp_path / "S", progress=False, rig=rig)
        event = "stalled: it reports 120.000 deg after a move to 240.000 deg" if kind == "stall" else "no 'ok'"
        assert any(event in e for e in out.session.read_record(2).events)
    else:
        with pytest.raises(CaptureFault, match=match):
            start_scan(rig_path, tmp_path / "S", progress=False, rig=rig)
    assert assert_intact(tmp_path / "S").completed_indices() == done


def test_a_stalled_turntable_that_never_arrives_stops_the_scan(tmp_path):
    rig_path = write_rig(tmp_path)
    rig = flaky_rig(rig_path, turntable={k: "stall" for k in range(2, 10)})
    with pytest.raises(CaptureFault, match=r"station 1: turntable move to 120 deg failed \(3 attempts\): "
                                           r"turntable stalled"):
        start_scan(rig_path, tmp_path / "S", progress=False, rig=rig)
    assert assert_intact(tmp_path / "S").completed_indices() == [0]


def test_the_command_line_prints_one_line_with_the_resume_command(tmp_path, monkeypatch, capsys):
    rig_path = write_rig(tmp_path)
    real = scan_session.build_rig
    monkeypatch.setattr(scan_session, "build_rig", lambda rf: flaky_rig(rf.path, turntable={2: "unplug"}))
    code = main(["scan", "--rig", str(rig_path), "--out", str(tmp_path / "S"), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1
    assert re.fullmatch(rf"scanner: error: station 1: turntable move to 120 deg failed \(3 attempts\): "
                        rf".*disconnected.*; the session is intact: fix the cause, then resume with: "
                        rf"scanner scan --resume {re.escape(str(tmp_path / 'S'))}", err[0])
    monkeypatch.setattr(scan_session, "build_rig", real)
    assert main(["scan", "--resume", str(tmp_path / "S"), "--no-progress", "--no-reconstruct"]) == 0
    assert assert_intact(tmp_path / "S").completed_indices() == [0, 1, 2]


# --- through the real Horus driver and the emulated firmware -------------------------------------------
@pytest.fixture
def sim_horus():
    """The Horus driver and firmware emulator, and a sim backend that binds its world to it by name."""
    import sim.firmware

    return sim.firmware


@pytest.mark.parametrize("fault, match", [
    ("hang&at=0.25", r"station 1: turntable move to 120 deg failed: .*did not finish"),
    ("disconnect", r"station 1: turntable move to 120 deg failed: .*(disconnect|unplug|gone)")])
def test_horus_firmware_faults_stop_the_scan_and_it_resumes(tmp_path, sim_horus, fault, match):
    name = f"faults-{fault.split('&')[0]}-{tmp_path.name}"
    port = f'port = "sim-horus://{name}?fault={fault}&move=1"'
    rig_path = write_rig(tmp_path, on_fault="stop", turntable="horus", port=port)
    with pytest.raises(CaptureFault, match=match):
        start_scan(rig_path, tmp_path / "S", progress=False)
    session = assert_intact(tmp_path / "S")
    assert session.completed_indices() == [0]
    # The fault is part of the port's URL: "fixing the cause" is opening the board without it.
    fixed = write_rig(tmp_path / "fixed", on_fault="stop", turntable="horus", port=f'port = "sim-horus://{name}"')
    out = resume_scan(tmp_path / "S", progress=False, rig=build_rig(load_rig_file(fixed)))
    assert out.summary.captured == [1, 2] and assert_intact(tmp_path / "S").completed_indices() == [0, 1, 2]


def test_a_streaming_camera_may_skip_frame_numbers_when_told(tmp_path):
    rig_path = write_rig(tmp_path)
    rig_path.write_text(rig_path.read_text().replace("retry_wait_s = 0", 'retry_wait_s = 0\ndropped_frames = "accept"'))
    out = start_scan(rig_path, tmp_path / "S", progress=False,
                     rig=flaky_rig(rig_path, camera={5: "skip", 9: "stale"}))
    events = out.session.read_record(0).events
    assert len(events) == 1 and "stale" in events[0]       # the gap is accepted, the stale frame is not
    assert_intact(tmp_path / "S")
