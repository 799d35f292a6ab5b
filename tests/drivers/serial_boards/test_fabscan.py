"""The FabScan board driver against expected-protocol transcripts of two firmware generations, and fakes.

The transcripts (``transcripts/fabscan_*.txt``) are written from the firmware's behaviour
(``docs/firmware.md``); ``tests/sim/firmware`` replays the same files against the emulator.
"""

from __future__ import annotations

import logging
import os

import pytest

from drivers.device import Device
from drivers.errors import DeviceError, DeviceTimeoutError
from drivers.rig import Rig
from drivers.serial_boards.fabscan import FabScanBoard, firmware_date
from tests.drivers.serial_boards.transcript_port import Exchange, TranscriptPort, load


def ex(cmd: str, out: bytes = b"", *, prompt: bytes | None = b">\r\n") -> Exchange:
    """An exchange as the newer firmware answers: the echo, the output lines, the prompt."""
    return Exchange(cmd.encode() + b"\n", cmd.encode() + b"\n" + out + (prompt or b""))


CLEAR = Exchange(b"\n", b"\n>\r\n")
CONNECT = [CLEAR, ex("M200", b"v.20190211\r\n"), ex("M201", b"1\r\n"), ex("M22"), ex("M20")]


@pytest.mark.parametrize("transcript, backward, scaler", [("fabscan_v.20190211_session.txt", False, 4),
                                                          ("fabscan_v.20170318_session.txt", True, 1)])
def test_session_follows_the_transcript(transcript, backward, scaler, caplog):
    port = TranscriptPort(load(transcript))
    board = FabScanBoard(port, boot_s=0.01)
    with board, board.turntable as tt, board.laser as laser:
        assert (board.moves_backward, board.scaler) == (backward, scaler)
        tt.set_motor(True)
        tt.rotate_to(11.25)
        assert tt.position_deg == 11.25
        laser.set_laser(0, True)
        laser.set_laser(0, False)
        tt.rotate_to(-11.25)
        assert tt.position_deg == -11.25        # turned forward to 348.75 on the newer firmware: the same angle
    port.assert_done()
    assert ("does not report its board" in caplog.text) == backward


def test_firmware_dates():
    assert [firmware_date(v) for v in ("v.20190211", "v.20170318", "v20160506", "v.160506")] == \
        [20190211, 20170318, 20160506, 20160506]
    with pytest.raises(ValueError):
        firmware_date("Marlin 1.1.9")


def test_angles_are_quantised_to_steps_and_backward_moves_go_forward():
    port = TranscriptPort(CONNECT + [ex("M17"), ex("G02 T36 F300"), ex("G02 T12764 F300"), ex("M18")])
    board = FabScanBoard(port, boot_s=0)
    with board.turntable as tt:
        tt.set_motor(True)
        tt.rotate_to(1.0)               # 8.89 steps -> 9, x4 motor steps
        assert tt.position_deg == pytest.approx(9 * 360 / 3200)
        tt.home()                       # the driver's zero: nothing sent
        assert tt.position_deg == 0
        tt.rotate_to(-1.0)              # -9 steps: forward 3191 steps instead
        assert tt.position_deg == pytest.approx(-9 * 360 / 3200)
        tt.rotate_to(359.0)             # the same place as -1 deg: nothing sent
    port.assert_done()


def test_long_moves_are_split_for_the_firmwares_16_bit_numbers():
    port = TranscriptPort(CONNECT + [ex("M17"), ex("G02 T32767 F300"), ex("G02 T15233 F300"), ex("M18")])
    board = FabScanBoard(port, boot_s=0, steps_per_rev=12800)     # one turn: 51200 motor steps
    with board.turntable as tt:
        tt.set_motor(True)
        tt.rotate_to(337.5)             # 12000 steps = 48000 motor steps
    port.assert_done()


def test_inverted_motor_turns_the_other_way_round():
    port = TranscriptPort(CONNECT + [ex("M17"), ex("G02 T12400 F300"), ex("M18")])
    board = FabScanBoard(port, boot_s=0, invert=True)
    with board.turntable as tt:
        tt.set_motor(True)
        tt.rotate_to(11.25)             # +100 steps for the platform = -100 for the motor: forward 3100
        assert tt.position_deg == 11.25
    port.assert_done()


def test_views_share_one_connection_in_a_rig():
    port = TranscriptPort(CONNECT + [ex("M19"), ex("M20")])
    board = FabScanBoard(port, boot_s=0, steps_per_rev=6400)
    with Rig(camera=Device("camera"), turntable=board.turntable, laser=board.laser):
        board.laser.set_laser(1, True)
    port.assert_done()
    assert not board.is_connected


def test_old_firmware_without_board_query_is_accepted_with_a_warning(caplog):
    port = TranscriptPort([Exchange(b"\n", b"\n>"), ex("M200", b"v.20160506\r\n", prompt=b">"),
                           ex("M201", prompt=b">"), ex("M22", prompt=b">"), ex("M20", prompt=b">")])
    with caplog.at_level(logging.WARNING), FabScanBoard(port, boot_s=0) as board:
        assert board.board_id is None and board.moves_backward and board.scaler == 1
    assert "does not report its board" in caplog.text
    port.assert_done()


def test_a_line_end_left_over_before_the_echo_is_skipped():
    port = TranscriptPort([CLEAR, Exchange(b"M200\n", b"\r\nM200\nv.20190211\r\n>\r\n"), ex("M201", b"1\r\n"),
                           ex("M22"), ex("M20")])
    with FabScanBoard(port, boot_s=0) as board:
        assert board.firmware_version == "v.20190211"


@pytest.mark.parametrize("exchanges, message", [
    ([CLEAR, ex("M200", b"Marlin 1.1.9\r\n")], r"answered the version query M200 with \['Marlin 1\.1\.9'\]"),
    ([CLEAR, ex("M200", b"v.20190211\r\n"), ex("M201", b"ok\r\n")], r"board query M201 with \['ok'\]"),
    ([CLEAR, Exchange(b"M200\n", b"\x8c\xf1?\x13\r\n")], r"echoed .* for 'M200': a wrong baud rate"),
    ([CLEAR, ex("M200", b"x\r\n" * 20)], r"keeps sending lines in answer to 'M200'"),
])
def test_wrong_or_garbled_firmware_is_a_clear_error(exchanges, message):
    port = TranscriptPort(exchanges)
    with pytest.raises(DeviceError, match=message):
        FabScanBoard(port, boot_s=0).open()
    assert not port.is_open


def test_silent_board_times_out():
    port = TranscriptPort([Exchange(b"\n", b""), Exchange(b"M200\n", b"")])
    with pytest.raises(DeviceTimeoutError, match=r"no reply from the FabScan board .* echo of 'M200'"):
        FabScanBoard(port, boot_s=0, timeout_s=0.1).open()


def test_a_move_without_its_prompt_loses_the_position_until_reopened():
    port = TranscriptPort(CONNECT + [ex("M17"), ex("G02 T400 F300", prompt=None), ex("M18")])
    board = FabScanBoard(port, boot_s=0, stall_margin_s=0.1)
    with board.turntable as tt:
        tt.set_motor(True)
        with pytest.raises(DeviceTimeoutError, match=r"did not finish its move to 11.25 deg .*stopped answering"):
            tt.rotate_to(11.25)
        with pytest.raises(DeviceError, match="position .* is unknown .*reopen"):
            _ = tt.position_deg
        with pytest.raises(DeviceError, match="position .* is unknown"):
            tt.rotate_to(11.25)     # repeating a relative move could turn it twice: refused
    port.assert_done()


@pytest.mark.hardware
@pytest.mark.skipif(not os.environ.get("SCANNER_FABSCAN_PORT"), reason="set SCANNER_FABSCAN_PORT to a FabScan port")
def test_real_board_moves_and_switches_lasers():
    board = FabScanBoard(os.environ["SCANNER_FABSCAN_PORT"])
    with board, board.turntable as tt, board.laser as laser:
        tt.set_motor(True)
        tt.rotate_to(10)
        assert tt.position_deg == pytest.approx(10, abs=360 / 3200)
        tt.rotate_to(0)
        assert tt.position_deg == pytest.approx(0, abs=360 / 3200)
        for i in range(2):
            laser.set_laser(i, True)
            assert laser.is_on(i)
            laser.set_laser(i, False)
            assert not laser.is_on(i)
