"""The serial connection helper: opening, reading lines, and errors that say what to do."""

from __future__ import annotations

import pytest
import serial

from drivers.errors import DeviceError, DeviceNotOpenError, DeviceTimeoutError
from drivers.serial_boards.port import DeviceDisconnectedError, SerialConnection


def test_missing_port_says_how_to_find_the_right_one():
    with pytest.raises(DeviceError, match=r"cannot open the turntable on /dev/ttyNOPE0: .*plugged in"):
        SerialConnection("/dev/ttyNOPE0", device="the turntable").open()


def test_unknown_url_scheme_mentions_the_simulator():
    with pytest.raises(DeviceError, match=r"nope://x: .*import sim.firmware"):
        SerialConnection("nope://x", device="the board").open()


def test_lines_and_timeouts_over_pyserial_loopback():
    with SerialConnection("loop://", device="the echo", timeout_s=0.05, line_ending="\r\n") as conn:
        conn.send("hello")
        assert conn.read_line() == "hello"
        conn.send_bytes(b"a\nb\npartial")
        assert conn.wait(0.02) == ["a", "b"]
        with pytest.raises(DeviceTimeoutError, match=r"incomplete reply b'partial'"):
            conn.read_line(timeout_s=0.02)
        with pytest.raises(DeviceTimeoutError, match=r"no reply from the echo on loop:// within 0.02 s .*powered"):
            conn.read_line(timeout_s=0.02, waiting_for="nothing")
    with pytest.raises(DeviceNotOpenError):
        conn.send("x")


class Unplugged:
    """A pyserial stand-in whose device has gone."""

    is_open = True
    port = "/dev/ttyUSB9"
    timeout = 1.0

    def write(self, data):
        raise serial.SerialException("write failed: [Errno 5] Input/output error")

    def close(self):
        pass


def test_io_errors_become_disconnect_errors_and_mark_the_link_broken():
    conn = SerialConnection(Unplugged(), device="the Horus board")
    conn.open()
    with pytest.raises(DeviceDisconnectedError, match=r"lost the connection to the Horus board on /dev/ttyUSB9 "
                                                       r"while sending 'M17' .*unplugged"):
        conn.send("M17")
    assert conn.broken
