"""Framing and wording of the Directed Perception PTU-46 ASCII protocol, for the emulator.

docs/rig.md fixes the framing and the verbose texts it spells out. Where it is silent this module
uses the real unit's wording as far as it is known (DP and FLIR manuals, drivers written
against real units), and otherwise a choice of ours, marked "ours" below:

- commands: ``<cmd><value><delim>`` sets, ``<cmd><delim>`` queries; delimiter space or CR,
  LF ignored anywhere, letters case-insensitive, stray delimiters ignored;
- replies end CR LF: ``*`` success, ``* <result>`` query, ``! <message>`` error. With echo on,
  the line starts with the command exactly as received, delimiter included;
- terse mode answers a numeric query with ``* <number>``; verbose mode with the texts in
  ``AXIS_QUERY_TEXT``. ``E``, ``F``, ``L``, ``C`` and ``V`` answer with the same text in both
  modes (drivers written against real units expect that of E and C);
- ``PA``: ``* Pan acceleration is 2000 positions/sec^2``; ``PB``: ``* Current Pan base speed
  is 100 positions/sec``; ``PL``: ``* Minimum Pan speed is 10 positions/sec``; ``PD``:
  ``* Current Pan speed is 0 positions/sec``; ``PNU``/``PXU`` (ours): ``* Minimum Pan user
  position is -3090``;
- ``L``: ``* Limit bounds are ENABLED (soft limits enabled)`` or ``* Limit bounds are
  DISABLED (hard limits only: use care)``; ``F``: ``* ASCII verbose mode`` /
  ``* ASCII terse mode``; ``C``: ``* Independent speed control mode`` /
  ``* Pure Velocity speed control mode``;
- errors: ``! Illegal Command`` (unknown command); ``! Illegal Command Argument`` (ours:
  a value that is not an integer, ``PPX`` being PP with argument X; a value on a query-only
  command; a non-positive acceleration); ``! Maximum allowable Pan position is 3090`` and
  ``! Minimum allowable ...``; ``! Pan speed cannot exceed 6000 positions/sec`` and (ours)
  ``! Pan speed cannot be less than 10 positions/sec``.
"""

from __future__ import annotations

from dataclasses import dataclass

DELIMITERS = b" \r"
MAX_COMMAND_LEN = 80  # a longer run without a delimiter is answered as one illegal command

VERSION = "Pan-Tilt Controller v2.0.4, (C)2010 Directed Perception, Inc., All Rights Reserved"
ILLEGAL_COMMAND = "Illegal Command"
ILLEGAL_ARGUMENT = "Illegal Command Argument"
RESET_PROGRESS = "!T!T!P!P*"  # tilt then pan find both their limit switches

# Per-axis parameter letters (after the P or T) -> verbose query text.
AXIS_QUERY_TEXT = {
    "P": "Current {axis} position is {v}",
    "O": "Target {axis} position is {v}",
    "S": "Target {axis} speed is {v} positions/sec",
    "A": "{axis} acceleration is {v} positions/sec^2",
    "B": "Current {axis} base speed is {v} positions/sec",
    "U": "Maximum {axis} speed is {v} positions/sec",
    "L": "Minimum {axis} speed is {v} positions/sec",
    "D": "Current {axis} speed is {v} positions/sec",
    "N": "Minimum {axis} position is {v}",
    "X": "Maximum {axis} position is {v}",
    "NU": "Minimum {axis} user position is {v}",
    "XU": "Maximum {axis} user position is {v}",
    "R": "{v} seconds arc per position",
}
QUERY_ONLY_AXIS_PARAMS = frozenset({"N", "X", "R"})
HALTS = frozenset({"H", "HP", "HT"})
GLOBAL_COMMANDS = (
    HALTS
    | {"A", "I", "S", "R", "L", "LE", "LD", "C", "CI", "CV", "V"}
    | {"E", "EE", "ED", "F", "FT", "FV"}
)
KNOWN_COMMANDS = GLOBAL_COMMANDS | {a + p for a in "PT" for p in AXIS_QUERY_TEXT}


@dataclass(frozen=True)
class Command:
    raw: bytes
    """The command exactly as received, delimiter included (what echo repeats)."""
    name: str
    """Upper-case command letters (``PP``, ``PNU``, ``A``)."""
    arg: str | None
    """The text after the letters, None for a query."""

    @property
    def axis(self) -> str | None:
        """``Pan`` or ``Tilt`` for a per-axis command, else None."""
        if len(self.name) >= 2 and self.name[0] in "PT" and self.name[1:] in AXIS_QUERY_TEXT:
            return "Pan" if self.name[0] == "P" else "Tilt"
        return None

    @property
    def param(self) -> str:
        """The axis parameter letters (``P`` for PP, ``NU`` for PNU)."""
        return self.name[1:]


def split_commands(buf: bytearray) -> list[bytes]:
    """Remove and return every complete command in ``buf`` (delimiter included)."""
    if b"\n" in buf:
        buf[:] = buf.replace(b"\n", b"")
    out: list[bytes] = []
    while buf:
        ends = [i for i in (buf.find(b" "), buf.find(b"\r")) if i >= 0]
        if not ends:
            if len(buf) > MAX_COMMAND_LEN:
                out.append(bytes(buf))
                buf.clear()
            break
        end = min(ends) + 1
        token = bytes(buf[:end])
        del buf[:end]
        if len(token) > 1:  # a lone delimiter is not a command
            out.append(token)
    return out


def parse(raw: bytes) -> Command:
    """Split a command into its name, the longest known one its letters start with (as the
    unit's parser reads character by character), and the argument after it."""
    body = raw.rstrip(DELIMITERS).decode("latin-1").upper()
    n = 0
    while n < len(body) and "A" <= body[n] <= "Z":
        n += 1
    name = next((body[:k] for k in range(n, 0, -1) if body[:k] in KNOWN_COMMANDS), body[:n])
    return Command(raw=raw, name=name, arg=body[len(name) :] or None)


def parse_int(arg: str) -> int | None:
    """The integer value of an argument, None when it is not one."""
    text = arg.strip()
    digits = text[1:] if text[:1] in "+-" else text
    if not digits.isdigit() or not digits.isascii():
        return None
    return int(text)


def format_reply(cmd: Command, body: str, echo: bool) -> bytes:
    """One reply line: the echo (if on), the body (``*``, ``* ...`` or ``! ...``), CR LF."""
    return (cmd.raw if echo else b"") + body.encode("ascii") + b"\r\n"


def axis_query_body(param: str, axis: str, value: int | float | str, verbose: bool) -> str:
    text = str(value)
    if verbose:
        text = AXIS_QUERY_TEXT[param].format(axis=axis, v=value)
    return "* " + text


def limit_error(axis: str, value: int, low: int, high: int) -> str | None:
    """The unit's refusal of a target outside [low, high], None when inside."""
    if value > high:
        return f"! Maximum allowable {axis} position is {high}"
    if value < low:
        return f"! Minimum allowable {axis} position is {low}"
    return None


def speed_error(axis: str, value: int, low: int, high: int) -> str | None:
    """The unit's refusal of a speed outside [low, high], None when inside."""
    if value > high:
        return f"! {axis} speed cannot exceed {high} positions/sec"
    if value < low:
        return f"! {axis} speed cannot be less than {low} positions/sec"
    return None
