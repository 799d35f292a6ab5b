"""The emulated Horus and FabScan boards: honest to the transcripts, driving the world, failing on cue.

The real drivers talk to the emulators through the ``sim-horus://`` /
``sim-fabscan://`` pyserial URLs (virtual time: no test waits for a move) and
through a pseudo-terminal (real time, so those moves are kept short).
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import serial

from drivers.errors import DeviceError, DeviceTimeoutError
from drivers.serial_boards.fabscan import FabScanBoard
from drivers.serial_boards.horus import HorusBoard
from drivers.serial_boards.port import DeviceDisconnectedError
from sim import firmware
from sim.clock import VirtualClock
from sim.firmware import registry
from sim.firmware.pty import EmulatorPty
from sim.rig_config import SimRigConfig
from sim.world.scene import World
from tests.drivers.serial_boards.transcript_port import load, replay


@pytest.fixture(autouse=True)
def fresh_registry():
    """Each test starts without boards of the names it uses and leaves none behind (others' are kept)."""
    before = set(registry._boards)
    for name in ("replay", "bench", "noisy", "fs", "proto", "f", "u", "s", "x", "pty", "pty-u"):
        registry.unregister(name)
    yield
    for name in set(registry._boards) - before:
        registry.unregister(name)


def make_world(**mechanics) -> tuple[World, VirtualClock]:
    v = np.array([[0.05, 0, 0], [-0.05, 0.05, 0], [-0.05, -0.05, 0], [0, 0, 0.08]])
    f = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]])
    return World(v, f, SimRigConfig(**mechanics)), VirtualClock()


def trapezoid_s(distance: float, speed: float, accel: float) -> float:
    """Rest-to-rest time, written here independently of both the driver and the emulator."""
    ramp_distance = speed * speed / accel                 # distance spent accelerating + braking
    if distance >= ramp_distance:
        return 2 * speed / accel + (distance - ramp_distance) / speed
    return 2 * math.sqrt(distance / accel)


# The same transcripts the driver tests replay keep the emulators honest.
@pytest.mark.parametrize("url, transcript, final_deg", [
    ("sim-horus://replay", "horus_session.txt", 45.0),          # homed at 90, then -45
    ("sim-fabscan://replay", "fabscan_session.txt", -11.25),
    ("sim-horus://replay?fault=stall&move=1", "horus_stall_recovery.txt", 10.0125),
])
def test_emulator_answers_the_transcripts(url, transcript, final_deg):
    world, clock = make_world(angle_error_std_deg=0.0, backlash_deg=0.0)
    firmware.register_world("replay", world, clock)
    port = serial.serial_for_url(url, timeout=1)
    replay(port, load(transcript))
    port.close()
    assert world.lasers_on == [False, False]
    assert world.true_angle_deg == pytest.approx(final_deg)


def test_horus_moves_take_realistic_virtual_time_and_drive_the_world():
    world, clock = make_world(angle_error_std_deg=0.0, backlash_deg=0.1)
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
    assert clock.now_s >= 5.5 - 1e-9
    assert time.perf_counter() - t_wall < 2.0           # 5.5 s of moves passed in virtual time


def test_positioning_error_matches_the_rig_config():
    world, clock = make_world(angle_error_std_deg=0.05, backlash_deg=0.0)
    firmware.register_world("noisy", world, clock, seed=3)
    errors = []
    with HorusBoard("sim-horus://noisy", speed_deg_s=2000, acceleration_deg_s2=20000) as board, board.turntable as tt:
        tt.set_motor(True)
        for k in range(1, 201):
            tt.rotate_to(k * 0.45)                      # 4 motor steps: no quantisation error
            errors.append(world.true_angle_deg - tt.position_deg)
    assert abs(np.mean(errors)) < 0.012 and 0.04 < np.std(errors) < 0.06


def test_fabscan_moves_in_steps_and_blocks_until_done():
    world, clock = make_world(angle_error_std_deg=0.0, backlash_deg=0.0)
    firmware.register_world("fs", world, clock)
    with FabScanBoard("sim-fabscan://fs", speed_steps_s=1000, acceleration_steps_s2=150) as board, \
            board.turntable as tt, board.laser as laser:
        tt.set_motor(True)
        t0 = clock.now_s
        tt.rotate_to(360)                                # 3200 steps
        assert clock.now_s - t0 == pytest.approx(trapezoid_s(3200, 1000, 200))   # the firmware's own accel
        assert world.true_angle_deg == pytest.approx(360)
        laser.set_laser(0, True)
        assert world.lasers_on == [True, False]        # laser 0 is the right laser, M21
        laser.set_laser(1, True)
        assert world.lasers_on == [True, True]
    assert world.lasers_on == [False, False]            # closing switches them off


def test_horus_protocol_details():
    port = serial.serial_for_url("sim-horus://proto", timeout=0.5)
    port.write(b"\x18")
    assert port.read_until(b"]\r\n") == b"\r\nHorus 0.2 ['$' for help]\r\n"
    for sent, reply in [(b"G1X10\r\n", b"error: Undefined feed rate\r\n"), (b"G7\r\n", b"error: Unsupported command\r\n"),
                        (b"m17\r\n", b"ok\r\n"), (b"g1 f10\r\n", b"ok\r\n"), (b"G1X10\r\n", b"ok\r\n")]:
        port.write(sent)
        assert port.read_until(b"\r\n") == reply
    port.write(b"?")                                     # right after queuing: running
    assert port.read_until(b"\r\n").startswith(b"<Run,MPos:0.000")
    port.timeout = 0.5
    port.read(100)                                       # let 0.5 s pass
    port.write(b"?")
    status = port.read_until(b"\r\n")
    mid = float(status.split(b"MPos:")[1].split(b",")[0])
    assert status.startswith(b"<Run") and 0.5 < mid < 5.0
    port.close()


@pytest.mark.parametrize("url, board, message", [
    ("sim-horus://f?fault=no_reply", HorusBoard, r"no reply from the Horus board .* is it powered"),
    ("sim-horus://f?fault=wrong_banner", HorusBoard, r"answered the reset with .*Grbl 0\.9j"),
    ("sim-horus://f?fault=garbage&after=2", HorusBoard, r"unexpected reply .* to '\$120=200'.*baud rate"),
    ("sim-fabscan://f?fault=no_reply", FabScanBoard, r"no reply from the FabScan board .* is it powered"),
    ("sim-fabscan://f?fault=wrong_banner", FabScanBoard, r"M200 with \['Marlin 1\.1\.9'\]"),
    ("sim-fabscan://f?fault=garbage&after=1", FabScanBoard, r"echoed .* for 'M201'.*baud rate"),
])
def test_connection_faults_end_in_clear_errors(url, board, message):
    with pytest.raises(DeviceError, match=message):
        board(url).open()


@pytest.mark.parametrize("url, board", [("sim-horus://f?fault=no_reply&after=6", HorusBoard),
                                        ("sim-fabscan://f?fault=no_reply&after=4", FabScanBoard)])
def test_a_board_that_hangs_mid_session_times_out(url, board):
    b = board(url)
    with b.turntable as tt, pytest.raises(DeviceTimeoutError, match="no reply .*M17"):
        tt.set_motor(True)


@pytest.mark.parametrize("scheme, board", [("sim-horus", HorusBoard), ("sim-fabscan", FabScanBoard)])
def test_unplug_mid_move_then_resume(scheme, board):
    world, clock = make_world(angle_error_std_deg=0.0, backlash_deg=0.0)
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
def test_stalled_move_then_resume(scheme, board):
    world, clock = make_world(angle_error_std_deg=0.0, backlash_deg=0.0)
    firmware.register_world("s", world, clock)
    url = f"{scheme}://s?fault=stall&move=1"
    b = board(url, stall_margin_s=0.5)
    with b.turntable as tt:
        tt.set_motor(True)
        t0 = clock.now_s
        with pytest.raises(DeviceTimeoutError, match=r"did not finish its move to 90 deg.*resume the session"):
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
    if scheme == "sim-fabscan":                       # the FabScan board must be reopened (it reboots)
        with board(url).turntable as tt:
            tt.set_motor(True)
            tt.rotate_to(5)
        assert 5 < world.true_angle_deg < 95


def test_bad_url_options_are_rejected():
    with pytest.raises(DeviceError, match="unknown option"):
        HorusBoard("sim-horus://x?faults=stall").open()
    with pytest.raises(DeviceError, match="unknown fault 'jam'"):
        HorusBoard("sim-horus://x?fault=jam").open()


def test_drivers_over_a_pseudo_terminal():
    world, clock = make_world(angle_error_std_deg=0.0, backlash_deg=0.0)
    firmware.register_world("pty", world, clock)
    with EmulatorPty(firmware.boot_firmware("horus", "pty"), time_scale=4.0) as path:
        assert path.startswith("/dev/")
        with HorusBoard(path, speed_deg_s=400, acceleration_deg_s2=4000) as b, b.turntable as tt, b.laser as laser:
            tt.set_motor(True)
            tt.rotate_to(20)
            laser.set_laser(0, True)
            assert world.lasers_on[0]
        assert world.true_angle_deg == pytest.approx(20.025, abs=0.06)   # quantised to 1/8.89 deg steps
    with EmulatorPty(firmware.boot_firmware("fabscan", "pty"), time_scale=4.0) as path:
        with FabScanBoard(path, boot_s=0, speed_steps_s=2000, acceleration_steps_s2=800) as b, b.turntable as tt:
            tt.set_motor(True)
            tt.rotate_to(4.5)                           # 40 steps: ~0.45 s of firmware time
        assert world.true_angle_deg == pytest.approx(20.025 + 4.5, abs=0.06)


def test_unplug_over_a_pseudo_terminal():
    fw = firmware.boot_firmware("horus", "pty-u", fault=firmware.FaultPlan("disconnect"))
    with EmulatorPty(fw, time_scale=4.0) as path, pytest.raises(DeviceDisconnectedError, match="lost the connection"), \
            HorusBoard(path, speed_deg_s=400, acceleration_deg_s2=4000) as b, b.turntable as tt:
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
