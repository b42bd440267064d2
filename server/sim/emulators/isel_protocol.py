"""Parsing for the ISEL CNC protocol, as the camera stand's controller reads it.

A command is ``@`` + device number + command, ended by CR (LF tolerated). Every command
answers with one character: ``0`` (handshake) or an error code (``ErrorCode``). The break
character 0xFD is not a command: it is executed on arrival and answers nothing itself (see
``server.sim.emulators.isel``).

Forms understood (device number 0, ``n`` a decimal integer, optional sign):

- ``@07``: initialise 3 axes. Any other axis specification replies ``3``: the stand's
  controller drives exactly x, y and z.
- ``@0R<mask>``, ``@0n<mask>``: reference run, virtual zero; mask bits x=1, y=2, z=4.
- ``@0A n,n,n,n,n,n[,n,n]``, ``@0M ...``: relative / absolute move, steps and speed per axis.
  With 3 axes ISEL gives z two slots (z1 then z2): the 7th and 8th numbers are that second
  z slot (docs/rig.md's trailing ``,0,30``). 6 or 8 numbers are accepted.
- ``@0d n,n,n``: reference speeds; ``@0P``: position.

Whitespace after the command letter and around numbers is tolerated. A command for another
device number is ignored (no reply), as a controller on a shared line ignores it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import Enum


class ErrorCode(bytes, Enum):
    """The one-character replies (``OK`` is the handshake)."""

    OK = b"0"
    NUMBER = b"1"  # a character that is not part of a number
    LIMIT = b"2"  # a limit switch tripped: the axes stopped and need a new reference run
    AXIS_COUNT = b"3"
    NO_AXIS = b"4"  # axis not defined, or the controller not initialised (no @07 yet)
    SYNTAX = b"5"
    PARAM_COUNT = b"7"
    SYSTEM = b"9"
    SPEED = b"D"
    USER_STOP = b"F"
    REFERENCE = b"R"  # a move before the axis was referenced


BREAK = b"\xfd"
"""The ISEL break character: stops the running move or reference run (its reply: ``F``)."""

MIN_SPEED = 30
MAX_SPEED = 10000
"""Step rates the controller accepts, steps/s (outside: ``D``)."""

_NUMBER = re.compile(r"[+-]?\d+")
_DIGITS = "0123456789"


class IselError(Exception):
    def __init__(self, code: ErrorCode) -> None:
        super().__init__(code.name)
        self.code = code


@dataclass(frozen=True)
class Command:
    letter: str
    """``"init"`` for ``@0<axes>``, else the command letter (case matters: ``d``, ``n``)."""
    args: tuple[int, ...]


def _numbers(body: str) -> tuple[int, ...]:
    if not body:
        return ()
    fields = [f.strip() for f in body.split(",")]
    if not all(_NUMBER.fullmatch(f) for f in fields):
        raise IselError(ErrorCode.NUMBER)
    return tuple(int(f) for f in fields)


# Parameter counts per command letter.
_COUNTS: dict[str, tuple[int, ...]] = {
    "A": (6, 8),
    "M": (6, 8),
    "R": (1,),
    "n": (1,),
    "d": (3,),
    "P": (0,),
}


def parse(raw: bytes) -> Command | None:
    """One command line (delimiter included or not); None if addressed to another device."""
    line = raw.decode("latin-1").strip("\r\n")
    # ASCII digits only: str.isdigit() takes "²" too, which int() refuses.
    if len(line) < 3 or line[0] != "@" or line[1] not in _DIGITS:
        raise IselError(ErrorCode.SYNTAX)
    if line[1] != "0":
        return None
    rest = line[2:]
    if rest[0] in _DIGITS:
        if not all(c in _DIGITS for c in rest):
            raise IselError(ErrorCode.NUMBER)
        return Command("init", (int(rest),))
    letter, body = rest[0], rest[1:].strip()
    counts = _COUNTS.get(letter)
    if counts is None:
        raise IselError(ErrorCode.SYNTAX)
    args = _numbers(body)
    if len(args) not in counts:
        raise IselError(ErrorCode.PARAM_COUNT)
    return Command(letter, args)


def axis_mask(value: int) -> list[int]:
    """Axis indices (0 x, 1 y, 2 z) of a mask; ``4`` for bits no axis answers to."""
    if not 1 <= value <= 7:
        raise IselError(ErrorCode.NO_AXIS)
    return [i for i in range(3) if value & (1 << i)]


def check_speeds(speeds: list[int]) -> None:
    if any(not MIN_SPEED <= v <= MAX_SPEED for v in speeds):
        raise IselError(ErrorCode.SPEED)


def format_position(counters: list[int]) -> bytes:
    """``0`` then 6 hex digits per axis, 24-bit two's complement."""
    return b"0" + b"".join(f"{c & 0xFFFFFF:06X}".encode() for c in counters)
