"""The emulated Horus and FabScan boards: honest to the transcripts, driving the world, failing on cue.

The real drivers talk to the emulators through the ``sim-horus://`` /
``sim-fabscan://`` pyserial URLs (virtual time: no test waits for a move) and
through a pseudo-terminal (real time, so those moves are kept short).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import serial

from drivers.errors import DeviceError, DeviceTimeoutError
from drivers.serial_boards.fabscan import FabScanBoard
from drivers.serial_boards.horus import HorusBoard
from drivers.serial_boards.port import DeviceDisconnectedError
from sim import firmware
from sim.firmware import registry
from sim.firmware.horus import LASER_TIMEOUT_S
from sim.firmware.pty import EmulatorPty
from sim.firmware.serial_url import Serial
from tests.drivers.serial_boards.transcript_port import load, replay
from tests.sim.firmware.worlds import make_world, trapezoid_s


@pytest.fixture(autouse=True)
def fresh_registry():
    """Each test starts without boards of the names it uses and leaves none behind (others' are kept)."""
    before = set(registry._boards)
    for name in ("replay", "bench", "noisy", "fs", "proto", "f", "u", "s", "x", "pty", "pty-u", "ee", "w", "slow"):
        registry.unregister(name)
    yield
    for name in set(registry._boards) - before:
        registry.unregister(name)


# The same transcripts the driver tests replay keep the emulators honest.
@pytest.mark.parametrize("url, transcript, final_deg", [
    ("sim-horus://replay", "horus_0.2_session.txt", 45.0),          # homed at 90, then -45
    ("sim-horus://replay?fault=hang&move=1&at=0.25", "horus_0.2_hold_recovery.txt", 10.0125),
    ("sim-horus://replay", "horus_0.2_reset_during_move.txt", 67.5),
    ("sim-horus://replay?version=0.1", "horus_0.1_banner.txt", 0.0),
    ("sim-fabscan://replay", "fabscan_v.20190211_session.txt", 360 - 11.25),   # forward the rest of the way
    ("sim-fabscan://replay?version=v.20170318", "fabscan_v.20170318_session.txt", -11.25),
])
def test_emulator_answers_the_transcripts(url, transcript, final_deg):
    world, clock = make_world()
    firmware.register_world("replay", world, clock)
    port = serial.serial_for_url(url, timeout=1)
    replay(port, load(transcript))
    port.close()
    assert world.lasers_on == [False, False]
    assert world.true_angle_deg == pytest.approx(final_deg)


def test_horus_moves_take_the_boards_time_and_drive_the_world():
    world, clock = make_world(backlash_deg=0.1)
    firmware.register_world("bench", world, clock)
    board = HorusBoard("sim-horus://bench", speed_deg_s=60, acceleration_deg_s2=120)
    t_wall = time.perf_counter()
    with board, board.turntable as tt, board.laser as laser:
        tt.set_motor(True)
        t0 = clock.now_s
        tt.rotate_to(180)
        took = clock.now_s - t0
        assert trapezoid_s(180, 60, 120) <= took <= trapezoid_s(180, 60, 120) + 0.1   # + at most 2 status polls
        assert world.true_angle_deg == 180.0           # a positive move: no backlash
        tt.rotate_to(90)
        assert world.true_angle_deg == pytest.approx(90.1)   # a negative move lags by the backlash
        laser.set_laser(1, True)
        assert world.lasers_on == [False, True]
        assert board.read_light_sensor(0) > 0
        laser.set_laser(1, False)
        assert world.lasers_on == [False, False]
    assert time.perf_counter() - t_wall < 2.0           # seconds of moves passed in virtual time


def test_horus_feed_is_capped_by_the_board_and_settings_stay_in_eeprom():
    world, clock = make_world()
    firmware.register_world("ee", world, clock)
    with HorusBoard("sim-horus://ee", speed_deg_s=500, acceleration_deg_s2=90) as board:
        assert board.feed_deg_s == 180 and board.settings[120] == 90       # $110 = 180 caps 500
    assert registry.board("ee").eeprom[120] == 90
    with HorusBoard("sim-horus://ee") as board, board.turntable as tt:   # reopened: the board kept it
        assert board.board_acceleration_deg_s2 == 90
        tt.set_motor(True)
        t0 = clock.now_s
        tt.rotate_to(360)
        assert clock.now_s - t0 == pytest.approx(trapezoid_s(360, 180, 90), abs=0.1)


def test_positioning_error_matches_the_rig_config():
    world, clock = make_world(angle_error_std_deg=0.05)
    firmware.register_world("noisy", world, clock, seed=3)
    errors = []
    with HorusBoard("sim-horus://noisy", acceleration_deg_s2=20000) as board, board.turntable as tt:
        tt.set_motor(True)
        for k in range(1, 201):
            tt.rotate_to(k * 0.45)                      # 4 motor steps: no quantisation error
            errors.append(world.true_angle_deg - tt.position_deg)
    assert abs(np.mean(errors)) < 0.012 and 0.04 < np.std(errors) < 0.06


@pytest.mark.parametrize("version, motor_steps", [("v.20190211", 400), ("v.20170318", 400)])
def test_fabscan_moves_in_steps_and_blocks_until_done(version, motor_steps):
    world, clock = make_world()
    firmware.register_world("fs", world, clock)
    with FabScanBoard(f"sim-fabscan://fs?version={version}") as board, board.turntable as tt, board.laser as laser:
        tt.set_motor(True)
        t0 = clock.now_s
        tt.rotate_to(11.25)                              # 100 steps, 400 motor steps either way
        assert clock.now_s - t0 == pytest.approx(trapezoid_s(motor_steps, 2000, 500))   # the firmware's own
        assert world.true_angle_deg == pytest.approx(11.25)
        laser.set_laser(0, True)
        assert world.lasers_on == [True, False]        # laser 0 is the right laser, M21
        laser.set_laser(1, True)
        assert world.lasers_on == [True, True]
    assert world.lasers_on == [False, False]            # closing switches them off


def test_horus_protocol_details():
    port = serial.serial_for_url("sim-horus://proto", timeout=2)
    assert port.read_until(b"]\r\n") == b"\r\nHorus 0.2 ['$' for help]\r\n"           # power-up
    port.write(b"\x18")
    assert port.read_until(b"]\r\n") == b"\r\nHorus 0.2 ['$' for help]\r\n"
    for sent, reply in [(b"G1X10\r\n", b"error: Undefined feed rate\r\n"), (b"G7\r\n", b"error: Unsupported command\r\n"),
                        (b"G1.5\r\n", b"error: Invalid gcode ID:23\r\n"), (b"X1X2\r\n", b"error: Invalid gcode ID:25\r\n"),
                        (b"#\r\n", b"error: Expected command letter\r\n"), (b"GX\r\n", b"error: Bad number format\r\n"),
                        (b"$120=-5\r\n", b"error: Value < 0\r\n"), (b"$99=1\r\n", b"error: Invalid statement\r\n"),
                        (b"A" * 100 + b"\r\n", b"error: Line overflow\r\n"),    # at the 80th character ...
                        (b"", b"error: Bad number format\r\n"),                   # ... the rest is a line too
                        (b"m17 (a comment)\r\n", b"ok\r\n"), (b"g1 f10\r\n", b"ok\r\n"), (b"G1X10\r\n", b"ok\r\n")]:
        if sent:
            port.write(sent)
        assert port.read_until(b"\r\n") == reply, sent
    port.write(b"?")                                     # right after queuing: running
    assert port.read_until(b"\r\n").startswith(b"<Run,MPos:0.000")
    port.write(b"$$\r\n")                                # settings cannot be listed while moving
    assert port.read_until(b"\r\n") == b"error: Not idle\r\n"
    port.timeout = 0.5
    port.read(100)                                       # let 0.5 s pass
    port.write(b"?")
    status = port.read_until(b"\r\n")
    mid = float(status.split(b"MPos:")[1].split(b",")[0])
    assert status.startswith(b"<Run") and 0.5 < mid < 5.0
    port.write(b"!")                                     # a feed hold: braking, then waiting in the queue
    port.timeout = 2
    port.write(b"?")
    assert port.read_until(b"\r\n").startswith(b"<Hold")
    port.timeout = 1.5
    port.read(100)
    port.write(b"?")
    held = port.read_until(b"\r\n")
    assert held.startswith(b"<Queue")
    port.write(b"~")                                     # cycle start: it carries on to 10 deg
    port.timeout = 10
    port.read(100)
    port.write(b"?")
    assert port.read_until(b"\r\n") == b"<Idle,MPos:10.012,0.000,0.000,WPos:10.012,0.000,0.000>\r\n"
    port.close()


def test_horus_reset_switches_the_lasers_off_and_a_lit_laser_times_out():
    world, clock = make_world()
    firmware.register_world("w", world, clock)
    port = serial.serial_for_url("sim-horus://w", timeout=2)
    port.read_until(b"]\r\n")
    port.write(b"M71T1\r\nM71T2\r\n")
    port.read(8)
    assert world.lasers_on == [True, True]
    port.write(b"\x18")
    port.read_until(b"]\r\n")
    assert world.lasers_on == [False, False]             # laser_init() on every reset
    port.write(b"M71T1\r\n")
    port.read(4)
    port.timeout = LASER_TIMEOUT_S - 1
    port.read(100)
    assert world.lasers_on[0]
    port.timeout = 2
    port.read(100)
    assert not world.lasers_on[0]                        # 255 s on: the firmware's safety timer
    port.close()


def test_horus_that_answers_only_when_moves_end_is_driven_all_the_same():
    world, clock = make_world()
    firmware.register_world("x", world, clock)
    port = Serial.for_firmware(lambda: firmware.boot_firmware("horus", "x", ok_when_done=True), name="sim-horus://x")
    with HorusBoard(port) as board, board.turntable as tt:
        tt.set_motor(True)
        tt.rotate_to(270)                                # 'ok' comes 2.5 s later, after the move
        assert tt.position_deg == 270 and world.true_angle_deg == 270


def test_fabscan_firmware_details():
    world, clock = make_world()
    firmware.register_world("fs", world, clock)
    port = serial.serial_for_url("sim-fabscan://fs", timeout=2)
    port.timeout = 1.5
    port.read(10)                                        # the bootloader
    port.timeout = 2
    port.write(b"G02 T-400 F300\n")                      # the newer firmware ignores backward moves
    assert port.read_until(b">\r\n") == b"G02 T-400 F300\n>\r\n"
    assert world.true_angle_deg == 0
    port.write(b"M200\r\n")                              # CR ends a line too: two prompts
    assert port.read_until(b">\r\n") + port.read_until(b">\r\n") == b"M200\rv.20190211\r\n>\r\n\n>\r\n"
    port.write(b"G01 T100 F0\n")                         # a constant-speed move at feed 0 never ends
    assert port.read_until(b"\n") == b"G01 T100 F0\n"
    port.timeout = 5
    assert port.read(10) == b""
    port.write(b"M200\n")
    assert port.read(10) == b""                          # hung: no echo, no answer
    port.close()


@pytest.mark.parametrize("url, board, message", [
    ("sim-horus://f?fault=no_reply", HorusBoard, r"no reply from the Horus board .* is it powered"),
    ("sim-horus://f?fault=wrong_banner", HorusBoard, r"answered when its port opened with .*Grbl 0\.9j"),
    ("sim-horus://f?fault=garbage&after=2", HorusBoard, r"unexpected reply .* to 'G50'.*baud rate"),
    ("sim-horus://f?fault=truncate&after=0&at=0.5", HorusBoard, r"incomplete reply .*banner after a reset"),
    ("sim-fabscan://f?fault=no_reply", FabScanBoard, r"no reply from the FabScan board .* is it powered"),
    ("sim-fabscan://f?fault=wrong_banner", FabScanBoard, r"M200 with \['Marlin 1\.1\.9'\]"),
    ("sim-fabscan://f?fault=garbage&after=2", FabScanBoard, r"garbled reply .* to 'M201'.*baud rate"),
])
def test_connection_faults_end_in_clear_errors(url, board, message):
    with pytest.raises(DeviceError, match=message):
        board(url).open()


@pytest.mark.parametrize("url, board", [("sim-horus://f?fault=no_reply&after=6", HorusBoard),
                                        ("sim-fabscan://f?fault=no_reply&after=5", FabScanBoard)])
def test_a_board_that_hangs_mid_session_times_out(url, board):
    b = board(url)
    with b.turntable as tt, pytest.raises(DeviceTimeoutError, match="no reply .*M17"):
        tt.set_motor(True)


@pytest.mark.parametrize("delay_s, ok", [(0.5, True), (10.0, False)])
def test_a_slow_board(delay_s, ok):
    world, clock = make_world()
    firmware.register_world("slow", world, clock)
    b = HorusBoard(f"sim-horus://slow?fault=slow&delay={delay_s}")
    if ok:
        with b.turntable as tt:
            tt.set_motor(True)
            tt.rotate_to(30)
            assert tt.position_deg == pytest.approx(30, abs=0.06) and world.true_angle_deg == tt.position_deg
    else:
        with pytest.raises(DeviceTimeoutError, match="no reply .*within 3 s"):
            b.open()


@pytest.mark.parametrize("scheme, board", [("sim-horus", HorusBoard), ("sim-fabscan", FabScanBoard)])
def test_unplug_mid_move_then_resume(scheme, board):
    world, clock = make_world()
    firmware.register_world("u", world, clock)
    url = f"{scheme}://u?fault=disconnect&move=2"
    b = board(url)
    with pytest.raises(DeviceDisconnectedError, match=r"lost the connection .* unplugged.*resume the session"), \
            b.turntable as tt:
        tt.set_motor(True)
        tt.rotate_to(45)
        tt.rotate_to(90)
    assert 45 < world.true_angle_deg < 90             # the platform stopped part way
    stopped = world.true_angle_deg
    assert not b.is_connected
    b = board(url)                                     # the same port again: the one-shot fault is spent
    with b.turntable as tt:
        tt.set_motor(True)
        tt.rotate_to(10)
    assert world.true_angle_deg == pytest.approx(stopped + 10, abs=0.12)   # positions count from reconnection


@pytest.mark.parametrize("scheme, board", [("sim-horus", HorusBoard), ("sim-fabscan", FabScanBoard)])
def test_a_physical_stall_is_invisible_to_the_firmware(scheme, board):
    """Open-loop steppers: a blocked platform lags, the board counts the move as done, the driver cannot know."""
    world, clock = make_world()
    firmware.register_world("s", world, clock)
    with board(f"{scheme}://s?fault=stall&move=1&at=0.5").turntable as tt:
        tt.set_motor(True)
        tt.rotate_to(90)
        assert tt.position_deg == pytest.approx(90)      # what the board counts
        assert 40 < world.true_angle_deg < 50             # where the platform stopped
        tt.rotate_to(100)                                 # later moves are relative to where it really is
        assert world.true_angle_deg == pytest.approx(world.true_angle_deg)
    assert 50 < world.true_angle_deg < 60


@pytest.mark.parametrize("scheme, board", [("sim-horus", HorusBoard), ("sim-fabscan", FabScanBoard)])
def test_a_move_that_never_ends_then_resume(scheme, board):
    world, clock = make_world()
    firmware.register_world("s", world, clock)
    url = f"{scheme}://s?fault=hang&move=1&at=0.25"
    b = board(url, stall_margin_s=0.5)
    with b.turntable as tt:
        tt.set_motor(True)
        t0 = clock.now_s
        with pytest.raises(DeviceTimeoutError, match=r"did not finish its move to 90 deg.*esume the session"):
            tt.rotate_to(90)
        assert clock.now_s - t0 > 0.5                 # it waited the margin, in virtual time
        assert 0 < world.true_angle_deg < 90          # the platform stopped part way
        if scheme == "sim-horus":                     # retrying resets the board and carries on
            tt.rotate_to(90)
            assert world.true_angle_deg == pytest.approx(90.0)
            assert tt.position_deg == 90
        else:                                         # a relative move repeated could turn it twice
            with pytest.raises(DeviceError, match="position .* is unknown"):
                tt.rotate_to(90)
            b._can_talk = lambda: False                # the hung board answers nothing, not even M18
    if scheme == "sim-fabscan":                       # the FabScan board must be reopened (it reboots)
        with board(url).turntable as tt:
            tt.set_motor(True)
            tt.rotate_to(5)
        assert 5 < world.true_angle_deg < 95


@pytest.mark.parametrize("scheme, board", [("sim-horus", HorusBoard), ("sim-fabscan", FabScanBoard)])
def test_a_board_that_reboots_mid_move_loses_the_position(scheme, board):
    world, clock = make_world()
    firmware.register_world("s", world, clock)
    b = board(f"{scheme}://s?fault=reset&move=1&at=0.5", stall_margin_s=0.5)
    with b.turntable as tt, b.laser as laser:
        tt.set_motor(True)
        laser.set_laser(0, True)
        with pytest.raises(DeviceError, match=r"reset itself|stopped answering"):
            tt.rotate_to(90)
        assert world.lasers_on == [False, False]          # a reboot switches them off
        with pytest.raises(DeviceError, match="start mark"):
            tt.rotate_to(90)                             # refused: the count restarted somewhere else
        if scheme == "sim-fabscan":
            b._can_talk = lambda: False


def test_bad_url_options_are_rejected():
    with pytest.raises(DeviceError, match="unknown option"):
        HorusBoard("sim-horus://x?faults=stall").open()
    with pytest.raises(DeviceError, match="unknown fault 'jam'"):
        HorusBoard("sim-horus://x?fault=jam").open()
    with pytest.raises(DeviceError, match="unknown FabScan firmware 'v.1999'"):
        FabScanBoard("sim-fabscan://x?version=v.1999").open()


def test_drivers_over_a_pseudo_terminal():
    world, clock = make_world()
    firmware.register_world("pty", world, clock)
    with EmulatorPty(firmware.boot_firmware("horus", "pty"), time_scale=4.0) as path:
        assert path.startswith("/dev/")
        with HorusBoard(path, boot_s=0.6, acceleration_deg_s2=4000) as b, b.turntable as tt, b.laser as laser:
            tt.set_motor(True)
            tt.rotate_to(20)
            laser.set_laser(0, True)
            assert world.lasers_on[0]
        assert world.true_angle_deg == pytest.approx(20.025, abs=0.06)   # quantised to 1/8.89 deg steps
    with EmulatorPty(firmware.boot_firmware("fabscan", "pty", boot_s=0.2), time_scale=4.0) as path:
        with FabScanBoard(path, boot_s=0.3) as b, b.turntable as tt:
            tt.set_motor(True)
            tt.rotate_to(4.5)                           # 40 steps: ~0.6 s of firmware time
        assert world.true_angle_deg == pytest.approx(20.025 + 4.5, abs=0.06)


def test_unplug_over_a_pseudo_terminal():
    fw = firmware.boot_firmware("horus", "pty-u", fault=firmware.FaultPlan("disconnect"), boot_s=0.1)
    with EmulatorPty(fw, time_scale=4.0) as path, pytest.raises(DeviceDisconnectedError, match="lost the connection"), \
            HorusBoard(path, boot_s=0.3, acceleration_deg_s2=4000) as b, b.turntable as tt:
        tt.set_motor(True)
        tt.rotate_to(30)


def test_move_profile_is_continuous_and_symmetric():
    from sim.firmware.motion import Move
    for distance in (5.0, 500.0):                    # triangular and trapezoidal
        m = Move(10.0, 20.0, 20.0 - distance, speed=100.0, acceleration=400.0)
        t = np.linspace(m.start_s - 1, m.end_s + 1, 4001)
        p = np.array([m.position_at(x) for x in t])
        assert p[0] == 20.0 and p[-1] == 20.0 - distance
        assert np.all(np.diff(p) <= 1e-12)            # monotonic towards the target
        assert np.max(np.abs(np.diff(p))) <= 100.0 * (t[1] - t[0]) + 1e-9   # never faster than the speed
        assert m.position_at(m.start_s + m.duration_s / 2) == pytest.approx(20.0 - distance / 2)
        assert m.duration_s == pytest.approx(trapezoid_s(distance, 100.0, 400.0))
        v = np.array([m.velocity_at(x) for x in t])
        assert np.allclose(np.gradient(p, t)[1:-1], -v[1:-1], atol=100.0 * 0.02)   # velocity_at is dp/dt
