"""Expected-protocol transcripts: (sent, reply) byte pairs, replayed against a driver or an emulator.

File format (``transcripts/*.txt``), one item per line, bytes written with
Python escapes (``\\r\\n``, ``\\x18``):

    # comment
    > bytes the host sends (one write)
    < bytes the device answers (several '<' lines are joined); before the
      first '>': what the device says by itself once its port is open
    = 1.5      the host lets 1.5 s pass before the next exchange (emulator replay only)

:class:`TranscriptPort` is a pyserial stand-in that checks every write
against the next exchange and answers with its reply (PyMeasure style);
:meth:`TranscriptPort.assert_done` checks that every exchange was used.
:func:`replay` plays the same exchanges against a real pyserial port object,
e.g. an emulator's ``sim-horus://`` port, and checks its replies.
"""

from __future__ import annotations

import codecs
from dataclasses import dataclass
from pathlib import Path

import serial

HERE = Path(__file__).parent / "transcripts"


@dataclass
class Exchange:
    sent: bytes
    reply: bytes = b""
    wait_before_s: float = 0.0
    line: int = 0


def _unescape(text: str) -> bytes:
    return codecs.escape_decode(text.encode("latin-1"))[0]


def load(name: str) -> list[Exchange]:
    exchanges: list[Exchange] = []
    wait = 0.0
    for no, raw in enumerate((HERE / name).read_text().splitlines(), start=1):
        if not raw.strip() or raw.startswith("#"):
            continue
        kind, text = raw[:1], raw[2:]
        if kind == ">":
            exchanges.append(Exchange(_unescape(text), wait_before_s=wait, line=no))
            wait = 0.0
        elif kind == "<":
            if not exchanges:
                exchanges.append(Exchange(b"", wait_before_s=wait, line=no))
                wait = 0.0
            exchanges[-1].reply += _unescape(text)
        elif kind == "=":
            wait += float(text)
        else:
            raise ValueError(f"{name}:{no}: expected '>', '<', '=' or '#', got {raw!r}")
    return exchanges


class TranscriptPort:
    """A fake pyserial port that insists on the transcript's writes, in order."""

    def __init__(self, exchanges: list[Exchange], *, port: str = "transcript://") -> None:
        self.exchanges = list(exchanges)
        self.used = 0
        self.port = port
        self.is_open = False
        self.timeout = 1.0
        self.write_timeout = 1.0
        self.baudrate = 115200
        self._out = bytearray()

    def open(self) -> None:
        self.is_open = True
        if self.used == 0 and self.exchanges and self.exchanges[0].sent == b"":
            self._out += self.exchanges[0].reply       # what the device says by itself on opening
            self.used = 1

    def close(self) -> None:
        self.is_open = False

    def write(self, data: bytes) -> int:
        assert self.used < len(self.exchanges), f"unexpected write {bytes(data)!r} after the transcript ended"
        ex = self.exchanges[self.used]
        assert bytes(data) == ex.sent, (f"exchange {self.used + 1} (line {ex.line}): expected {ex.sent!r}, "
                                        f"the driver wrote {bytes(data)!r}")
        self.used += 1
        self._out += ex.reply
        return len(data)

    def flush(self) -> None:
        pass

    @property
    def in_waiting(self) -> int:
        return len(self._out)

    def reset_input_buffer(self) -> None:
        self._out.clear()

    def read(self, size: int = 1) -> bytes:
        data = bytes(self._out[:size])
        del self._out[:size]
        return data

    def read_until(self, expected: bytes = b"\n", size: int | None = None) -> bytes:
        i = self._out.find(expected)
        n = len(self._out) if i < 0 else i + len(expected)
        return self.read(n if size is None else min(n, size))

    def assert_done(self) -> None:
        left = self.exchanges[self.used:]
        assert not left, f"{len(left)} exchange(s) not used, the first: {left[0].sent!r} (line {left[0].line})"


def replay(port: serial.SerialBase, exchanges: list[Exchange], *, reply_timeout_s: float = 60.0) -> None:
    """Play ``exchanges`` against a real pyserial port object and check every reply, and nothing more."""
    for i, ex in enumerate(exchanges, start=1):
        if ex.wait_before_s and ex.sent:
            port.timeout = ex.wait_before_s
            extra = port.read(4096)
            assert extra == b"", f"exchange {i} (line {ex.line}): unexpected output {extra!r} while waiting"
        if ex.sent:
            port.write(ex.sent)
        port.timeout = reply_timeout_s
        got = port.read(len(ex.reply)) if ex.reply else b""
        assert got == ex.reply, f"exchange {i} (line {ex.line}) {ex.sent!r}: expected {ex.reply!r}, got {got!r}"
        port.timeout = 0
        extra = port.read(4096)
        assert extra == b"", f"exchange {i} (line {ex.line}) {ex.sent!r}: unexpected extra output {extra!r}"
