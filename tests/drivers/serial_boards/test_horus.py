"""The Horus (Ciclop) board driver against expected-protocol transcripts and scripted fakes.

The transcripts (``transcripts/horus_*.txt``) are written from the firmware's behaviour
(``docs/firmware.md``); ``tests/sim/firmware`` replays the same files against the emulator.
"""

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
#: Connecting: the power-up banner, the reset, the status, $$, G50, the feed, lasers off.
CONNECT = load("horus_0.2_session.txt")[:8]
OK = b"ok\r\n"


def ex(command: str, reply: bytes = OK) -> Exchange:
    return Exchange(command.encode() + b"\r\n", reply)


def status(state: str, deg: float) -> Exchange:
    return Exchange(b"?", f"<{state},MPos:{deg:.3f},0.000,0.000,WPos:{deg:.3f},0.000,0.000>\r\n".encode())


def test_connect_is_what_the_transcript_starts_with():
    assert [e.sent for e in CONNECT] == [b"", b"\x18", b"?", b"$$\r\n", b"G50\r\n", b"G1F180\r\n", b"M70T1\r\n",
                                         b"M70T2\r\n"]


def test_session_follows_the_transcript():
    port = TranscriptPort(load("horus_0.2_session.txt"))
    board = HorusBoard(port)
    with board, board.turntable as tt, board.laser as laser:
        assert (board.feed_deg_s, board.board_acceleration_deg_s2) == (180.0, 180.0)   # from $$, not assumed
        assert board.steps_per_deg == pytest.approx(3200 / 360)
        tt.set_motor(True)
        tt.rotate_to(90)
        assert tt.position_deg == 90
        laser.set_laser(0, True)
        assert board.read_light_sensor(2) == 760
        assert not laser.is_on(1)                 # the driver switched laser 2 back off (the T-word quirk)
        laser.set_laser(0, False)
        tt.home()
        assert tt.position_deg == 0
        tt.rotate_by(-45)
        assert tt.position_deg == -45
    port.assert_done()
    assert not port.is_open     # the driver opened the fake, so it closed it


def test_a_move_that_does_not_end_is_retried_after_a_reset():
    port = TranscriptPort(load("horus_0.2_hold_recovery.txt"))
    board = HorusBoard(port, stall_margin_s=0.2)
    with board.turntable as tt:
        tt.set_motor(True)
        with pytest.raises(DeviceTimeoutError, match=r"did not finish its move to 10 deg.*still reports 'Queue'.*"
                                                     r"next move resets"):
            tt.rotate_to(10)
        with pytest.raises(DeviceError, match="position .* is unknown"):
            _ = tt.position_deg                  # never a stale angle
        tt.rotate_to(10)                         # resets the board, learns it stands at 2.475 deg, moves the rest
        assert tt.position_deg == pytest.approx(89 * 360 / 3200)      # 89 steps: the board's count
    port.assert_done()


def test_a_board_reset_during_a_move_is_unlocked():
    """ALARM before the banner, the lock message after it: the driver unlocks the board and carries on."""
    exchanges = load("horus_0.2_reset_during_move.txt")
    first = next(i for i, e in enumerate(exchanges) if e.sent == b"\x18")
    port = TranscriptPort(exchanges[first:])
    with HorusBoard(port, boot_s=0) as board:
        assert board.is_connected
    port.assert_done()


def test_views_share_one_connection_in_a_rig():
    """Opening turntable and laser in a Rig connects once; closing the last view disconnects."""
    port = TranscriptPort(CONNECT + [ex("M17"), ex("M71T2"), ex("M70T2"), ex("M18")])
    board = HorusBoard(port)
    rig = Rig(camera=Device("camera"), turntable=board.turntable, laser=board.laser)
    with rig:
        assert board.is_connected and port.is_open
        board.turntable.set_motor(True)
        board.laser.set_laser(1, True)
    port.assert_done()          # lasers off, then motor off, handshake once
    assert not board.is_connected and not port.is_open


def test_acceleration_is_written_only_when_asked_and_different():
    settings = CONNECT[3]
    port = TranscriptPort(CONNECT[:5] + [ex("$120=200"), ex("G1F150")] + CONNECT[6:])
    with HorusBoard(port, speed_deg_s=150, acceleration_deg_s2=200) as board:
        assert (board.feed_deg_s, board.board_acceleration_deg_s2) == (150, 200)
    port.assert_done()
    assert b"$120=180.000" in settings.reply
    port = TranscriptPort(CONNECT)
    with HorusBoard(port, acceleration_deg_s2=180):       # the board has it already: no EEPROM write
        pass
    port.assert_done()


def test_moves_are_timed_with_the_boards_settings():
    """A board with $110=30 and $120=60: the driver waits as long as that board takes."""
    slow = CONNECT[3].reply.replace(b"$110=180.000", b"$110=30.000").replace(b"$120=180.000", b"$120=60.000")
    port = WaitRecorder(CONNECT[:3] + [Exchange(b"$$\r\n", slow), ex("G50"), ex("G1F30")] + CONNECT[6:]
                        + [ex("M17"), ex("G1X90"), status("Run", 0), status("Idle", 90), ex("M18")])
    board = HorusBoard(port)
    with board.turntable as tt:
        assert (board.feed_deg_s, board.board_acceleration_deg_s2) == (30, 60)
        tt.set_motor(True)
        tt.rotate_to(90)
    port.assert_done()
    assert port.waits == [pytest.approx(move_duration_s(90, 30, 60))]     # the wait before the second poll


class WaitRecorder(TranscriptPort):
    """Records how long the driver lets pass listening (its reads of up to 4096 bytes)."""

    def __init__(self, exchanges):
        super().__init__(exchanges)
        self.waits = []

    def read(self, size=1):
        if size == 4096:
            self.waits.append(self.timeout)
        return super().read(size)


def test_no_move_for_the_current_step_and_motor_off_refused():
    port = TranscriptPort(CONNECT + [ex("M17"), ex("M18")])
    board = HorusBoard(port)
    with board.turntable as tt:
        with pytest.raises(DeviceError, match="motor is off"):
            tt.rotate_to(10)
        tt.set_motor(True)
        tt.rotate_to(0)                           # already there: nothing sent
        tt.rotate_to(0.04)                        # the same step (0.1125 deg a step): nothing sent
    port.assert_done()


def test_the_reported_angle_is_the_boards_step_count():
    port = TranscriptPort(CONNECT + [ex("M17"), ex("G1X1"), status("Idle", 1.012), ex("G1X2"), status("Idle", 1.012),
                                     ex("M18")])
    board = HorusBoard(port)
    with board.turntable as tt:
        tt.set_motor(True)
        tt.rotate_to(1)
        assert tt.position_deg == pytest.approx(9 * 360 / 3200)      # 8.89 steps -> 9
        with pytest.raises(DeviceError, match=r"stopped at 1.012 deg, not at 2.000 deg"):
            tt.rotate_to(2)
        assert tt.position_deg == pytest.approx(9 * 360 / 3200)      # where the board says it is
    port.assert_done()


def test_light_sensor_needs_an_open_board():
    with pytest.raises(DeviceNotOpenError):
        HorusBoard(TranscriptPort([])).read_light_sensor(0)


@pytest.mark.parametrize("banner, message", [
    (b"\r\nGrbl 1.1f ['$' for help]\r\n", r"Grbl 1\.1f.*not a Ciclop board.*Grbl 1.1f is not the Horus firmware"),
    (b"\r\nHorus 0.1 ['$' for help]\r\n", r"Horus 0\.1.*needs a firmware update"),
])
def test_other_firmware_names_what_it_received(banner, message):
    port = TranscriptPort([Exchange(b"", banner)])
    with pytest.raises(DeviceError, match=message):
        HorusBoard(port).open()
    assert not port.is_open
    port = TranscriptPort([Exchange(b"\x18", banner)])          # the same after a reset
    with pytest.raises(DeviceError, match=message):
        HorusBoard(port, boot_s=0).open()


def test_old_firmware_transcript_is_refused():
    port = TranscriptPort(load("horus_0.1_banner.txt"))
    with pytest.raises(DeviceError, match=r"Horus 0\.1 .*firmware update"):
        HorusBoard(port).open()


def test_silent_board_times_out_with_a_way_out():
    port = TranscriptPort([Exchange(b"\x18", b"")])
    with pytest.raises(DeviceTimeoutError, match=r"no reply from the Horus board on transcript:// .*is it powered"):
        HorusBoard(port, open_timeout_s=0.1).open()


@pytest.mark.parametrize("reply, message", [
    (b"error: Unsupported command\r\n", r"rejected 'M17'.*'error: Unsupported command'"),
    (b"\x8c\xf1?\x13\r\n", r"unexpected reply .* to 'M17': a wrong baud rate"),
    (BANNER, r"reset itself while answering 'M17'.*position is lost"),
    (b"ALARM: Hard/soft limit\r\n", r"reset itself while answering 'M17'"),
])
def test_bad_replies_are_clear_errors(reply, message):
    port = TranscriptPort(CONNECT + [ex("M17", reply)])
    board = HorusBoard(port)
    with board.turntable as tt, pytest.raises(DeviceError, match=message):
        tt.set_motor(True)


def test_a_board_that_reset_itself_refuses_moves_until_reopened():
    port = TranscriptPort(CONNECT + [ex("M17"), ex("G1X10", BANNER)])
    board = HorusBoard(port)
    with board.turntable as tt:
        tt.set_motor(True)
        with pytest.raises(DeviceError, match="reset itself"):
            tt.rotate_to(10)
        with pytest.raises(DeviceError, match="lost when the board reset itself.*start mark"):
            tt.rotate_to(10)
        with pytest.raises(DeviceError, match="unknown .*start mark"):
            _ = tt.position_deg
        board._can_talk = lambda: False           # the fake has nothing left to say: close without M18


def test_settings_missing_from_the_listing_are_an_error():
    port = TranscriptPort(CONNECT[:3] + [Exchange(b"$$\r\n", b"$0=10 (step pulse, usec)\r\nok\r\n")])
    with pytest.raises(DeviceError, match=r"did not report its settings \$100, \$110, \$120"):
        HorusBoard(port).open()


class StuckBoard(TranscriptPort):
    """Answers every status poll with a running move."""

    polls = 0

    def write(self, data):
        if data == b"?" and self.used >= len(CONNECT) + 2:
            self.polls += 1
            self._out += b"<Run,MPos:3.000,0.000,0.000,WPos:3.000,0.000,0.000>\r\n"
            return 1
        return super().write(data)


def test_a_move_that_never_ends_times_out_after_its_budget():
    port = StuckBoard(CONNECT + [ex("M17"), ex("G1X10"), ex("M18")])
    board = HorusBoard(port, stall_margin_s=0.2, poll_s=0.05)
    with board.turntable as tt:
        tt.set_motor(True)
        with pytest.raises(DeviceTimeoutError, match=r"did not finish its move to 10 deg.*still reports 'Run'"):
            tt.rotate_to(10)
    port.assert_done()
    expected = 2 * math.sqrt(10 / 180)
    budget = 1.25 * expected + 0.2
    assert port.polls == 2 + math.ceil((budget - expected) / 0.05 - 1e-9)   # at once, after expected, then polls


def test_inverted_motor_sends_negated_angles():
    port = TranscriptPort(CONNECT + [ex("M17"), ex("G1X-12.5"), status("Idle", -12.5), ex("M18")])
    board = HorusBoard(port, invert=True)
    with board.turntable as tt:
        tt.set_motor(True)
        tt.rotate_to(12.5)
        assert tt.position_deg == pytest.approx(12.5, abs=0.5 * 360 / 3200)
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
        assert board.settings[100] > 0            # read from the board
        tt.set_motor(True)
        tt.rotate_to(10)
        tt.rotate_to(0)
        assert tt.position_deg == 0
        for i in range(2):
            laser.set_laser(i, True)
            laser.set_laser(i, False)
        assert isinstance(board.read_light_sensor(0), int)
