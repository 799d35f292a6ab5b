"""The wire, adversarially: the Horus and FabScan drivers against their emulated firmwares with faults.

Hypothesis draws a board (firmware version included, another one's sometimes), a few faults
(:mod:`sim.firmware.faults`: noise and foreign lines in the replies, truncated and swapped replies,
a silent or slow board, a foreign banner, a stall, a hang, a reboot or an unplug in the middle of a
move) and a short session (moves, lasers, the light sensor), and runs the real driver through it in
virtual time. Whatever happens:

* every error is the driver's own (:class:`~drivers.errors.DeviceError`), naming the port and what to do;
* no call takes longer (in the board's time) than the timeouts and move budgets it was given;
* the angle reported after a move is the board's step count, the platform stands there (but for an
  open-loop stall, which no board can see), and after a failed move the driver reports no angle at
  all rather than a wrong one;
* faults that happen once are recovered from: reopening the board (as resuming a session does) works
  once they are spent.

The examples are fixed (the ``ci`` Hypothesis profile of ``tests/conftest.py``); set
``SCANNER_HYPOTHESIS_PROFILE=long`` for a long, fresh search.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import event, example, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.errors import InvalidArgument  # noqa: E402

from calibration.errors import ScannerError  # noqa: E402
from drivers.errors import DeviceError  # noqa: E402
from drivers.serial_boards.board import move_duration_s  # noqa: E402
from drivers.serial_boards.fabscan import FabScanBoard  # noqa: E402
from drivers.serial_boards.horus import HorusBoard  # noqa: E402
from sim.firmware.fabscan import FabScanFirmware  # noqa: E402
from sim.firmware.faults import BOARD_KINDS, MOVE_KINDS, REPLY_KINDS, FaultInjector, FaultPlan  # noqa: E402
from sim.firmware.horus import HorusFirmware  # noqa: E402
from sim.firmware.platform import Platform  # noqa: E402
from sim.firmware.serial_url import Serial  # noqa: E402
from tests.sim.firmware.worlds import make_world  # noqa: E402

ADVICE = re.compile(r"resume|reopen|check|choose|flash|switch|turn the platform|connect|update|move it again",
                    re.IGNORECASE)
#: Lines a board might really send out of turn: a stray ok, a stale status, alarms, other banners.
CONFUSING = [b"ok\r\n", b"error: Alarm lock\r\n", b"ALARM: Abort during cycle\r\n", b"['$H'|'$X' to unlock]\r\n",
             b"<Idle,MPos:1.000,0.000,0.000,WPos:1.000,0.000,0.000>\r\n", b"\r\nGrbl 0.9j ['$' for help]\r\n",
             b"\r\nHorus 0.3 ['$' for help]\r\n", b">\r\n", b">", b"v.20170318\r\n", b"\r\n", b"M200\n"]


def fault_plans() -> st.SearchStrategy[FaultPlan]:
    data = st.one_of(st.binary(min_size=1, max_size=12), st.sampled_from(CONFUSING))
    reply = st.builds(FaultPlan, st.sampled_from(REPLY_KINDS), after=st.integers(0, 14),
                      at=st.floats(0, 1), data=data)
    board = st.one_of(st.builds(FaultPlan, st.just("no_reply"), after=st.integers(0, 14)),
                      st.builds(FaultPlan, st.just("slow"), delay_s=st.floats(0.0, 4.0)),
                      st.builds(FaultPlan, st.just("wrong_banner")))
    move = st.builds(FaultPlan, st.sampled_from(MOVE_KINDS), move=st.integers(1, 4), at=st.floats(0.05, 0.95))
    return st.one_of(reply, reply, board, move, move)


@dataclass
class Scenario:
    kind: str
    version: str
    faults: list[FaultPlan]
    targets: list[float]
    lasers: list[int]
    light_sensor: bool
    ok_when_done: bool = False
    stale_input: bytes | None = None        # bytes a previous program left in a board that does not reboot
    persistent: bool = field(init=False)

    def __post_init__(self) -> None:
        self.persistent = any(f.kind in BOARD_KINDS for f in self.faults)


def scenarios(kind: str) -> st.SearchStrategy[Scenario]:
    versions = (st.sampled_from(["0.2"] * 8 + ["0.1", "0.3"]) if kind == "horus"
                else st.sampled_from(["v.20190211", "v.20170318"]))
    return st.builds(Scenario, st.just(kind), versions, st.lists(fault_plans(), max_size=3),
                     st.lists(st.floats(-400, 400).map(lambda a: round(a, 2)), min_size=1, max_size=4),
                     st.lists(st.integers(0, 1), max_size=3), st.booleans(), ok_when_done=st.booleans(),
                     stale_input=st.one_of(st.none(), st.binary(min_size=1, max_size=40)))


class Rig:
    """One simulated board: a world, its clock, its EEPROM and its fault memory, reopened at will."""

    def __init__(self, s: Scenario) -> None:
        self.s = s
        self.world, self.clock = make_world()
        self.platform = Platform(self.world)
        self.faults = FaultInjector(s.faults)
        self.eeprom: dict = {}
        self.name = f"sim-{s.kind}://prop"
        self.kept = None                       # a board that does not reboot when its port opens

    def boot(self):
        if self.kept is not None:
            return self.kept
        common = dict(clock=self.clock, platform=self.platform, faults=self.faults)
        if self.s.kind == "horus":
            fw = HorusFirmware(version=self.s.version, eeprom=self.eeprom, ok_when_done=self.s.ok_when_done,
                               **common)
        else:
            fw = FabScanFirmware(version=self.s.version, **common)
        if self.s.stale_input is not None:     # left booted and fed garbage before the driver comes
            self.clock.advance(2.0)
            fw.write(self.s.stale_input)
            self.kept = fw
        return fw

    def driver(self):
        port = Serial.for_firmware(self.boot, name=self.name)
        if self.s.kind == "horus":
            return HorusBoard(port, boot_s=0 if self.s.stale_input is not None else 2.0)
        return FabScanBoard(port)

    def physical_deg(self) -> float:
        return self.world.true_angle_deg


def note(text: str) -> None:
    """Record an outcome for ``--hypothesis-show-statistics`` (outside a Hypothesis test: nothing)."""
    try:
        event(text)
    except InvalidArgument:
        pass


def check_error(e: Exception, port: str) -> None:
    """The driver's own error, naming the port and the way out (other exceptions fail the test)."""
    assert isinstance(e, ScannerError), f"{type(e).__name__}: {e}"
    text = str(e)
    assert port in text, f"the error does not name the port: {text}"
    assert ADVICE.search(text), f"the error does not say what to do: {text}"


def same_angle(a: float, b: float, *, modulo: bool, tol: float) -> bool:
    d = a - b
    if modulo:
        d = (d + 180.0) % 360.0 - 180.0
    return abs(d) <= tol


def move_limit(board) -> float:
    """The longest a move may take by the driver's own contract: its budget (1.25 x the expected time of
    the longest move the scenarios ask for + the margin) for the reply and again for the end, a reset to
    recover from an earlier failure, and a bounded number of replies each within the timeout."""
    timeout = board._conn.timeout_s
    if isinstance(board, HorusBoard):
        expected = move_duration_s(800.0, board.feed_deg_s, board.board_acceleration_deg_s2)
        budget = 1.25 * expected + board.stall_margin_s
        return 2 * budget + board.poll_s + board.open_timeout_s + 12 * timeout
    steps = 800.0 / 360.0 * board.steps_per_rev
    budget = 1.25 * move_duration_s(steps, board.speed_steps_s, board.acceleration_steps_s2) + board.stall_margin_s
    return 3 * budget + 3 * timeout


def fired_since(rig: Rig, before: set[int]) -> set[str]:
    return {rig.faults.plans[i].kind for i in rig.faults._fired - before}


class Bounded:
    """Checks that a call takes no longer, in the board's virtual time, than its timeouts allow."""

    def __init__(self, rig: Rig, limit_s: float, what: str) -> None:
        self.rig, self.limit_s, self.what = rig, limit_s, what

    def __enter__(self):
        self.t0 = self.rig.clock.now_s

    def __exit__(self, *exc):
        took = self.rig.clock.now_s - self.t0
        assert took <= self.limit_s, f"{self.what} took {took:.1f} s of board time (limit {self.limit_s:.1f} s)"


def session(rig: Rig) -> bool:
    """One connection's session; True if it completed. Checks the invariants as it goes."""
    s = rig.s
    board = rig.driver()
    port = rig.name
    modulo = s.kind == "fabscan"
    step = 360 / 3200
    commands = 12 * board._conn.timeout_s                 # a handful of replies, each within its timeout
    stall_fired = False
    try:
        with Bounded(rig, 2.0 + 3.0 + commands + 2.0, "opening"):
            board.open()
        zero = rig.physical_deg()
        tt, laser = board.turntable, board.laser
        with tt, laser:
            tt.set_motor(True)
            for k, target in enumerate(s.targets):
                before = rig.faults._fired.copy()
                limit = move_limit(board)
                try:
                    with Bounded(rig, limit, f"a move to {target}"):
                        tt.rotate_to(target)
                except DeviceError as e:                 # never a wrong angle after a failure: none, or the right one
                    check_error(e, port)
                    try:
                        after = tt.position_deg
                    except DeviceError as e2:
                        check_error(e2, port)
                        note("after a failed move: no angle")
                    else:
                        note("after a failed move: an angle")
                        if not (stall_fired or "stall" in fired_since(rig, before)):
                            assert same_angle(rig.physical_deg() - zero, after, modulo=modulo, tol=1e-6), \
                                f"after {e}: the driver says {after}, the platform is at {rig.physical_deg() - zero}"
                    raise
                stall_fired |= "stall" in fired_since(rig, before)
                reported = tt.position_deg
                assert same_angle(reported, target, modulo=modulo, tol=0.5 * step + 1e-9), (reported, target)
                if not stall_fired:
                    assert same_angle(rig.physical_deg() - zero, reported, modulo=modulo, tol=1e-6), \
                        f"the driver says {reported}, the platform stands at {rig.physical_deg() - zero}"
                if k < len(s.lasers):
                    laser.set_laser(s.lasers[k], not laser.is_on(s.lasers[k]))
            if s.light_sensor and s.kind == "horus":
                assert board.read_light_sensor(1) > 0
        note("session completed")
        return True
    except DeviceError as e:
        check_error(e, port)
        note(f"session ended by {type(e).__name__}: {' '.join(str(e).split()[:5])}")
        return False
    finally:
        try:
            board.turntable.close()
            board.laser.close()
        except DeviceError as e:
            check_error(e, port)


def run(s: Scenario) -> None:
    rig = Rig(s)
    t0 = time.perf_counter()
    attempts = len(s.faults) + 2
    results = [session(rig) for _ in range(attempts)]
    assert time.perf_counter() - t0 < 60, "the emulated sessions took too long in wall time"
    refused = (s.kind == "horus" and s.version != "0.2") or any(f.kind == "wrong_banner" for f in s.faults)
    if refused:
        assert not any(results), "a foreign firmware was accepted"
    elif not s.persistent and not s.stale_input:
        assert results[-1], f"no recovery once the one-shot faults were spent: {results}"


#: An example costs a few milliseconds (virtual time): four times the profile's number of them.
EXAMPLES = 4 * settings().max_examples


#: Found by the ``long`` profile: a reboot during a move whose banner arrives behind a truncated 'ok' (so
#: the driver's next command drops it unread), once landing on the target's step (1 -> 0 deg: the
#: rebooted count 0 looks like arrival) and once off it (1 -> 2 deg: the count 0 was kept as the angle).
_BANNER_BEHIND_A_TRUNCATED_OK = [
    Scenario("horus", "0.2", [FaultPlan("garbage", after=0, data=b"\x00"), FaultPlan("truncate", after=9, at=0.5),
                              FaultPlan("reset", move=2, at=0.5)], targets, [0], False)
    for targets in ([1.0, 0.0], [1.0, 2.0])]


@settings(max_examples=EXAMPLES)
@given(scenarios("horus"))
@example(_BANNER_BEHIND_A_TRUNCATED_OK[0])
@example(_BANNER_BEHIND_A_TRUNCATED_OK[1])
def test_horus_driver_on_a_faulty_wire(s):
    run(s)


@settings(max_examples=EXAMPLES)
@given(scenarios("fabscan"))
def test_fabscan_driver_on_a_faulty_wire(s):
    run(s)


def test_a_recovered_board_reports_the_right_angle_after_every_kind_of_move_fault():
    """The deterministic corner of the properties above: each move fault on each board, then a resume."""
    for kind in ("horus", "fabscan"):
        for fault in MOVE_KINDS:
            s = Scenario(kind, "0.2" if kind == "horus" else "v.20190211", [FaultPlan(fault, move=1, at=0.3)],
                         [90.0, 180.0], [0], False)
            run(s)
