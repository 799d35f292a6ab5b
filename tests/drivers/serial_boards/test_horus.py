"""The Horus (Ciclop) board driver against expected-protocol transcripts and scripted fakes."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from drivers.device import Device
from drivers.errors import DeviceError, DeviceNotOpenError, DeviceTimeoutError
from drivers.rig import Rig
from drivers.serial_boards.board import move_duration_s
from drivers.serial_boards.horus import HorusBoard, _num
from tests.drivers.serial_boards.transcript_port import Exchange, TranscriptPort, load

BANNER = b"\r\nHorus 0.2 ['$' for help]\r\n"
CONNECT = [Exchange(b"\x18", BANNER)] + [Exchange(c + b"\r\n", b"ok\r\n") for c in
                                           (b"G50", b"$120=200", b"G1F200", b"M70T1", b"M70T2")]


def test_session_follows_the_transcript():
    port = TranscriptPort(load("horus_session.txt"))
    board = HorusBoard(port)
    with board, board.turntable as tt, board.laser as laser:
        tt.set_motor(True)
        tt.rotate_to(90)
        assert tt.position_deg == 90
        laser.set_laser(0, True)
        assert board.read_light_sensor(2) == 410
        laser.set_laser(0, False)
        tt.home()
        assert tt.position_deg == 0
        tt.rotate_by(-45)
        assert tt.position_deg == -45
    port.assert_done()
    assert not port.is_open     # the driver opened the fake, so it closed it


def test_views_share_one_connection_in_a_rig():
    """Opening turntable and laser in a Rig connects once; closing the last view disconnects."""
    port = TranscriptPort(CONNECT + [Exchange(b"M17\r\n", b"ok\r\n"), Exchange(b"M71T2\r\n", b"ok\r\n"),
                                     Exchange(b"M70T2\r\n", b"ok\r\n"), Exchange(b"M18\r\n", b"ok\r\n")])
    board = HorusBoard(port)
    rig = Rig(camera=Device("camera"), turntable=board.turntable, laser=board.laser)
    with rig:
        assert board.is_connected and port.is_open
        board.turntable.set_motor(True)
        board.laser.set_laser(1, True)
    port.assert_done()          # lasers off, then motor off, handshake once
    assert not board.is_connected and not port.is_open


def test_no_move_for_the_current_angle_and_motor_off_refused():
    port = TranscriptPort(CONNECT + [Exchange(b"M17\r\n", b"ok\r\n"), Exchange(b"M18\r\n", b"ok\r\n")])
    board = HorusBoard(port)
    with board.turntable as tt:
        with pytest.raises(DeviceError, match="motor is off"):
            tt.rotate_to(10)
        tt.set_motor(True)
        tt.rotate_to(0)   # already there: nothing sent
    port.assert_done()


def test_light_sensor_needs_an_open_board():
    with pytest.raises(DeviceNotOpenError):
        HorusBoard(TranscriptPort([])).read_light_sensor(0)


def test_wrong_firmware_names_what_it_received():
    port = TranscriptPort([Exchange(b"\x18", b"\r\nGrbl 1.1f ['$' for help]\r\n")])
    with pytest.raises(DeviceError, match=r"Grbl 1\.1f.*not a Ciclop board"):
        HorusBoard(port).open()
    assert not port.is_open


def test_silent_board_times_out_with_a_way_out():
    port = TranscriptPort([Exchange(b"\x18", b"")])
    with pytest.raises(DeviceTimeoutError, match=r"no reply from the Horus board on transcript:// .*is it powered"):
        HorusBoard(port, open_timeout_s=0.1).open()


@pytest.mark.parametrize("reply, message", [
    (b"error: Unsupported command\r\n", r"rejected 'M17'.*'error: Unsupported command'"),
    (b"\x8c\xf1?\x13\r\n", r"unexpected reply .* to 'M17': a wrong baud rate"),
    (BANNER, r"reset itself .*position is lost"),
])
def test_bad_replies_are_clear_errors(reply, message):
    port = TranscriptPort(CONNECT + [Exchange(b"M17\r\n", reply)])
    board = HorusBoard(port)
    with board.turntable as tt, pytest.raises(DeviceError, match=message):
        tt.set_motor(True)


class StuckBoard(TranscriptPort):
    """Answers every status poll with a running move."""

    polls = 0

    def write(self, data):
        if data == b"?":
            self.polls += 1
            self._out += b"<Run,MPos:3.000,0.000,0.000,WPos:3.000,0.000,0.000>\r\n"
            return 1
        return super().write(data)


def test_a_move_that_never_ends_is_a_stall():
    port = StuckBoard(CONNECT + [Exchange(b"M17\r\n", b"ok\r\n"), Exchange(b"G1X10\r\n", b"ok\r\n"),
                                 Exchange(b"M18\r\n", b"ok\r\n")])
    board = HorusBoard(port, stall_margin_s=0.2, poll_s=0.05)
    with board.turntable as tt:
        tt.set_motor(True)
        with pytest.raises(DeviceTimeoutError, match=r"did not finish its move to 10 deg.*stalled.*resume"):
            tt.rotate_to(10)
        assert tt.position_deg == 0      # the reported position stays the last completed one
    port.assert_done()
    expected = 2 * math.sqrt(10 / 200)
    budget = 1.25 * expected + 0.2
    assert port.polls == 1 + math.ceil((budget - expected) / 0.05 - 1e-9)


def test_a_stalled_move_is_retried_after_a_reset():
    port = TranscriptPort(load("horus_stall_recovery.txt"))
    board = HorusBoard(port, stall_margin_s=0.05, poll_s=0.05)
    with board.turntable as tt:
        tt.set_motor(True)
        with pytest.raises(DeviceTimeoutError, match=r"did not finish its move to 10 deg.*next move resets"):
            tt.rotate_to(10)
        tt.rotate_to(10)                 # resets the board, learns it stands at 4.95 deg, moves the rest
        assert tt.position_deg == 10
    port.assert_done()


def test_inverted_motor_sends_negated_angles():
    port = TranscriptPort(CONNECT + [Exchange(b"M17\r\n", b"ok\r\n"), Exchange(b"G1X-12.5\r\n", b"ok\r\n"),
                                     Exchange(b"?", b"<Idle,MPos:-12.500,0.000,0.000,WPos:-12.500,0.000,0.000>\r\n"),
                                     Exchange(b"M18\r\n", b"ok\r\n")])
    board = HorusBoard(port, invert=True)
    with board.turntable as tt:
        tt.set_motor(True)
        tt.rotate_to(12.5)
        assert tt.position_deg == 12.5
    port.assert_done()


def test_numbers_are_compact_gcode():
    assert [_num(v) for v in (90.0, -45.0, 0.45, -0.0, 1e-6, 12.34567)] == ["90", "-45", "0.45", "0", "0", "12.3457"]


@pytest.mark.parametrize("distance, speed, accel", [(90, 200, 200), (720, 200, 200), (1, 50, 1000), (0, 1, 1)])
def test_move_duration_matches_integrating_the_profile(distance, speed, accel):
    """Integrate v(t) = min(a t, v_max, a (T - t)) numerically and compare the distance covered."""
    total = move_duration_s(distance, speed, accel)
    t = np.linspace(0.0, total, 200001)
    v = np.minimum.reduce([accel * t, np.full_like(t, speed), accel * (total - t)])
    assert np.trapezoid(v, t) == pytest.approx(distance, abs=1e-3 * max(distance, 1))


@pytest.mark.hardware
@pytest.mark.skipif(not os.environ.get("SCANNER_HORUS_PORT"), reason="set SCANNER_HORUS_PORT to a Ciclop board's port")
def test_real_board_moves_and_switches_lasers():
    board = HorusBoard(os.environ["SCANNER_HORUS_PORT"])
    with board, board.turntable as tt, board.laser as laser:
        tt.set_motor(True)
        tt.rotate_to(10)
        tt.rotate_to(0)
        assert tt.position_deg == 0
        for i in range(2):
            laser.set_laser(i, True)
            laser.set_laser(i, False)
        assert isinstance(board.read_light_sensor(0), int)
