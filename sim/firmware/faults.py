"""Fault injection for the emulated boards: what goes wrong on the wire and in the machine, and when.

A :class:`FaultPlan` says what goes wrong and when; a :class:`FaultInjector`
carries one or several plans out for one firmware (and remembers, across
reopenings of the same simulated port, that a one-shot fault already happened,
so a session can resume after it). Kinds, in three groups
(``docs/firmware.md`` says which real failure each one stands for):

The board's answers (the reply to command line number ``after + 1``, once)
    ``garbage``    replaced by line noise (``data``, default :data:`GARBAGE`),
                   as a wrong baud rate or a bad cable gives;
    ``noise``      ``data`` inserted at fraction ``at`` of the reply;
    ``truncate``   cut at fraction ``at`` (the rest is lost);
    ``swap``       held back until after the next reply (two replies interleaved,
                   out of order).

The board as a whole (persistent for the port)
    ``no_reply``     after ``after`` command lines nothing is answered any more
                     (a hung board; ``after=0``: not even the first);
    ``slow``         every byte the board sends arrives ``delay_s`` late;
    ``wrong_banner`` the board identifies as another firmware (a foreign reset
                     banner on Horus, version on FabScan).

A move (number ``move``, counted from 1, or the first after ``after`` command
lines; once; ``at`` is the fraction of the move at which it strikes)
    ``stall``       a *physical* stall: the platform stops (a blocked platform,
                    a skipping stepper) while the firmware, which drives an
                    open-loop stepper, counts the move as done and says so.
                    Nothing on the wire shows it;
    ``hang``        the move never ends for the firmware: Horus enters a feed
                    hold (what a stray ``!`` on the line does) and reports
                    ``Hold``/``Queue`` until reset; FabScan's move loop never
                    returns (what a ``G01`` at feed 0 does): no prompt, no echo;
    ``reset``       the board reboots (a brown-out): position and lasers lost;
                    Horus prints its power-up banner, FabScan nothing;
    ``disconnect``  the port goes away, as if unplugged.

Commands are counted per connection: lines and soft resets, not status polls.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

REPLY_KINDS = ("garbage", "noise", "truncate", "swap")
BOARD_KINDS = ("no_reply", "slow", "wrong_banner")
MOVE_KINDS = ("stall", "hang", "reset", "disconnect")
KINDS = REPLY_KINDS + BOARD_KINDS + MOVE_KINDS
#: What a garbled line looks like: bytes a wrong baud rate typically produces, then a line end.
GARBAGE = b"\x8c\xf1?\x13\xfeK\xa7\xe2\r\n"


@dataclass(frozen=True)
class FaultPlan:
    """What goes wrong and when (see the module docstring)."""

    kind: str
    after: int = 0
    move: int | None = None
    at: float = 0.5
    delay_s: float = 0.0
    data: bytes = b""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"unknown fault {self.kind!r}; choose one of {', '.join(KINDS)}")
        if self.after < 0 or (self.move is not None and self.move < 1):
            raise ValueError(f"fault {self.kind}: after must be >= 0 and move >= 1, got after={self.after}, "
                             f"move={self.move}")
        if not 0.0 <= self.at <= 1.0 or self.delay_s < 0:
            raise ValueError(f"fault {self.kind}: at must be in [0, 1] and delay_s >= 0, got at={self.at}, "
                             f"delay_s={self.delay_s}")


class FaultInjector:
    """Applies :class:`FaultPlan` s; remembers which one-shot plans have fired."""

    def __init__(self, plans: FaultPlan | Iterable[FaultPlan] | None = None) -> None:
        if plans is None:
            plans = ()
        elif isinstance(plans, FaultPlan):
            plans = (plans,)
        self.plans = tuple(plans)
        self._fired: set[int] = set()

    @property
    def plan(self) -> FaultPlan | None:
        """The first plan (the only one of a URL's ``fault=``)."""
        return self.plans[0] if self.plans else None

    @property
    def fired(self) -> bool:
        return bool(self._fired)

    def _of(self, *kinds: str):
        return [(i, p) for i, p in enumerate(self.plans) if p.kind in kinds]

    def _fire(self, i: int) -> bool:
        if i in self._fired:
            return False
        self._fired.add(i)
        return True

    # The board as a whole.
    def silent(self, commands_done: int) -> bool:
        """Whether the board no longer answers after ``commands_done`` command lines."""
        return any(commands_done >= p.after for _, p in self._of("no_reply"))

    @property
    def delay_s(self) -> float:
        return max((p.delay_s for _, p in self._of("slow")), default=0.0)

    @property
    def wrong_banner(self) -> bool:
        return bool(self._of("wrong_banner"))

    # Replies.
    def reply(self, commands_done: int, data: bytes) -> tuple[bytes, bool]:
        """The reply to the command after ``commands_done`` lines as sent, and whether it is held back
        until after the next reply (``swap``)."""
        held = False
        for i, p in self._of(*REPLY_KINDS):
            if commands_done != p.after or not self._fire(i):
                continue
            cut = round(p.at * len(data))
            if p.kind == "garbage":
                data = p.data or GARBAGE
            elif p.kind == "noise":
                data = data[:cut] + (p.data or GARBAGE) + data[cut:]
            elif p.kind == "truncate":
                data = data[:cut]
            else:
                held = True
        return data, held

    # Moves.
    def move_fault(self, move_number: int, commands_done: int) -> FaultPlan | None:
        """The move fault striking move ``move_number`` (fires once), or None."""
        for i, p in self._of(*MOVE_KINDS):
            if i in self._fired:
                continue
            hit = move_number == p.move if p.move is not None else commands_done >= p.after
            if hit and self._fire(i):
                return p
        return None
