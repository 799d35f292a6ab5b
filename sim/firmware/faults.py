"""Fault injection for the emulated boards.

A :class:`FaultPlan` says what goes wrong and when; a :class:`FaultInjector`
carries it out for one firmware (and remembers, across reopenings of the same
simulated port, that a one-shot fault already happened, so a session can
resume after it). Kinds:

``no_reply``
    After ``after`` command lines, the board answers nothing any more (a hung
    board). With ``after=0`` it does not even answer the reset / first command.
    Persistent for the port.
``garbage``
    The reply to command line number ``after + 1`` is replaced by line noise
    (once).
``wrong_banner``
    The board identifies as another firmware: a foreign reset banner (Horus) or
    version (FabScan). Persistent.
``disconnect``
    Half way through move number ``move`` (counted from 1; or the first move
    after ``after`` command lines) the port goes away, as if unplugged (once).
``stall``
    Move number ``move`` never finishes: the platform stops half way and the
    board keeps reporting a running move until it is reset (once).

Commands are counted per connection: lines and soft resets, not status polls.
"""

from __future__ import annotations

from dataclasses import dataclass

KINDS = ("no_reply", "garbage", "wrong_banner", "disconnect", "stall")
_MOVE_KINDS = ("disconnect", "stall")
#: What a garbled line looks like: bytes a wrong baud rate typically produces, then a line end.
GARBAGE = b"\x8c\xf1?\x13\xfeK\xa7\xe2\r\n"


@dataclass(frozen=True)
class FaultPlan:
    """What goes wrong and when (see the module docstring)."""

    kind: str
    after: int = 0
    move: int | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown fault {self.kind!r}; choose one of {', '.join(KINDS)}")
        if self.after < 0 or (self.move is not None and self.move < 1):
            raise ValueError(f"fault {self.kind}: after must be >= 0 and move >= 1, got after={self.after}, "
                             f"move={self.move}")


class FaultInjector:
    """Applies a :class:`FaultPlan`; ``fired`` records that a one-shot fault happened."""

    def __init__(self, plan: FaultPlan | None) -> None:
        self.plan = plan
        self.fired = False

    def _is(self, kind: str) -> bool:
        return self.plan is not None and self.plan.kind == kind

    def silent(self, commands_done: int) -> bool:
        """Whether the board no longer answers after ``commands_done`` command lines."""
        return self._is("no_reply") and commands_done >= self.plan.after

    def garble(self, commands_done: int) -> bool:
        """Whether the reply to the command after ``commands_done`` lines is noise (fires once)."""
        if self._is("garbage") and not self.fired and commands_done == self.plan.after:
            self.fired = True
            return True
        return False

    @property
    def wrong_banner(self) -> bool:
        return self._is("wrong_banner")

    def move_fault(self, move_number: int, commands_done: int) -> str | None:
        """``"disconnect"``, ``"stall"`` or None for move ``move_number`` (fires once)."""
        if self.plan is None or self.plan.kind not in _MOVE_KINDS or self.fired:
            return None
        if self.plan.move is not None:
            hit = move_number == self.plan.move
        else:
            hit = commands_done >= self.plan.after
        if hit:
            self.fired = True
            return self.plan.kind
        return None
