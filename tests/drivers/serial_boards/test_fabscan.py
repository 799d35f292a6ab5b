"""The FabScan board driver against expected-protocol transcripts and scripted fakes."""

from __future__ import annotations

import logging
import os

import pytest

from drivers.device import Device
from drivers.errors import DeviceError, DeviceTimeoutError
from drivers.rig import Rig
from drivers.serial_boards.fabscan import FabScanBoard
from tests.drivers.serial_boards.transcript_port import Exchange, TranscriptPort, load


def ex(cmd: str, out: bytes = b"", *, prompt: bool = True) -> Exchange:
    """An exchange as the firmware answers: the echo, the output lines, the prompt."""
    return Exchange(cmd.encode() + b"\n", cmd.encode() + b"\n" + out + (b">\r\n" if prompt else b""))


CONNECT = [ex("M200", b"v.20190211\r\n"), ex("M201", b"1\r\n"), ex("M22"), ex("M20")]


def test_session_follows_the_transcript():
    port = TranscriptPort(load("fabscan_session.txt"))
    board = FabScanBoard(port, boot_s=0.01)
    with board, board.turntable as tt, board.laser as laser:
        assert (board.firmware_version, board.board_id) == ("v.20190211", 1)
        tt.set_motor(True)
        tt.rotate_to(11.25)
        assert tt.position_deg == 11.25
        laser.set_laser(0, True)
        laser.set_laser(0, False)
        tt.rotate_to(-11.25)
        assert tt.position_deg == -11.25
    port.assert_done()


def test_angles_are_quantised_to_steps():
    port = TranscriptPort(CONNECT + [ex("M17"), ex("G02 T9 F1000"), ex("G02 T-9 F1000"), ex("M18")])
    board = FabScanBoard(port, boot_s=0)
    with board.turntable as tt:
        tt.set_motor(True)
        tt.rotate_to(1.0)               # 8.89 steps -> 9
        assert tt.position_deg == pytest.approx(9 * 360 / 3200)
        tt.home()                       # the driver's zero: nothing sent
        assert tt.position_deg == 0
        tt.rotate_to(-1.0)
    port.assert_done()


def test_views_share_one_connection_in_a_rig():
    port = TranscriptPort(CONNECT + [ex("M19"), ex("M20")])
    board = FabScanBoard(port, boot_s=0, steps_per_rev=6400)
    with Rig(camera=Device("camera"), turntable=board.turntable, laser=board.laser):
        board.laser.set_laser(1, True)
    port.assert_done()
    assert not board.is_connected


def test_old_firmware_without_board_query_is_accepted_with_a_warning(caplog):
    port = TranscriptPort([ex("M200", b"v.20160506\r\n"), ex("M201"), ex("M22"), ex("M20")])
    with caplog.at_level(logging.WARNING), FabScanBoard(port, boot_s=0) as board:
        assert board.board_id is None
    assert "does not report its board" in caplog.text
    port.assert_done()


@pytest.mark.parametrize("exchanges, message", [
    ([ex("M200", b"Marlin 1.1.9\r\n")], r"answered the version query M200 with \['Marlin 1\.1\.9'\]"),
    ([ex("M200", b"v.20190211\r\n"), ex("M201", b"ok\r\n")], r"board query M201 with \['ok'\]"),
    ([Exchange(b"M200\n", b"\x8c\xf1?\x13\r\n")], r"echoed .* for 'M200': a wrong baud rate"),
])
def test_wrong_or_garbled_firmware_is_a_clear_error(exchanges, message):
    port = TranscriptPort(exchanges)
    with pytest.raises(DeviceError, match=message):
        FabScanBoard(port, boot_s=0).open()
    assert not port.is_open


def test_silent_board_times_out():
    port = TranscriptPort([Exchange(b"M200\n", b"")])
    with pytest.raises(DeviceTimeoutError, match=r"no reply from the FabScan board .* echo of 'M200'"):
        FabScanBoard(port, boot_s=0, timeout_s=0.1).open()


def test_a_move_without_its_prompt_is_a_stall():
    port = TranscriptPort(CONNECT + [ex("M17"), ex("G02 T100 F1000", prompt=False), ex("M18")])
    board = FabScanBoard(port, boot_s=0, stall_margin_s=0.1)
    with board.turntable as tt:
        tt.set_motor(True)
        with pytest.raises(DeviceTimeoutError, match=r"did not finish its move to 11.25 deg .*stalled.*resume"):
            tt.rotate_to(11.25)
        assert tt.position_deg == 0
    port.assert_done()


def test_non_blocking_move():
    port = TranscriptPort(CONNECT + [ex("M17"), ex("G01 T-50 F800"), ex("M18")])
    board = FabScanBoard(port, boot_s=0, speed_steps_s=800, invert=True)
    with board.turntable as tt:
        with pytest.raises(DeviceError, match="motor is off"):
            board.start_move_steps(50)
        tt.set_motor(True)
        board.start_move_steps(50)
        assert tt.position_deg == pytest.approx(50 * 360 / 3200)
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
