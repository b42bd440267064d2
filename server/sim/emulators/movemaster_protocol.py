"""Framing, parsing and formatting of the Mitsubishi Movemaster EX command family.

A command is a two-letter mnemonic, optional space, then comma-separated decimal numbers,
ended by CR (``MP 250.0,0.0,120.0,0.0,0.0\\r``). LF is taken as an end of command too and
empty commands are dropped, so that clients that send CR LF (several public Movemaster
libraries do) work. Mnemonics are case-insensitive. Numbers are taken to 0.1, the
controller's unit (mm or degrees).

Replies end in CR LF. Only two commands answer:

- ``ER``: the error state, one digit: ``0`` none, ``1`` error mode I (hardware-type),
  ``2`` error mode II (command or position error).
- ``WH``: the current pose, five signed numbers with one decimal, comma-separated, no
  spaces: ``+250.0,+0.0,+120.0,+0.0,+0.0`` (x, y, z in mm, pitch, roll in degrees).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

TERMINATORS = b"\r\n"
MAX_COMMAND_BYTES = 256

QUERIES = frozenset({"ER", "WH"})
"""Commands that reply."""
MOTION = frozenset({"NT", "MP", "DW", "MJ", "GO", "GC", "GW"})
"""Commands that move something (ignored in error state, discarded by a halt)."""

# Allowed argument counts per mnemonic. Leniency of ours: MP may leave out pitch and roll
# (kept as they are), MJ trailing joints (not turned).
ARITY: dict[str, tuple[int, int]] = {
    "NT": (0, 0),
    "SP": (1, 1),
    "MP": (3, 5),
    "DW": (3, 3),
    "MJ": (1, 5),
    "WH": (0, 0),
    "GO": (0, 0),
    "GC": (0, 0),
    "GW": (1, 1),
    "RS": (0, 0),
    "ER": (0, 0),
    "HL": (0, 0),
}


class CommandError(ValueError):
    """A command the controller rejects as such: it sets error mode II."""


@dataclass(frozen=True)
class Command:
    name: str
    args: tuple[float, ...] = ()


def split_commands(buf: bytearray) -> list[bytes]:
    """Remove and return every complete command in ``buf`` (terminator included)."""
    out: list[bytes] = []
    while True:
        ends = [i for i in (buf.find(b"\r"), buf.find(b"\n")) if i >= 0]
        if not ends:
            if len(buf) > MAX_COMMAND_BYTES:  # no terminator in sight: line noise
                buf.clear()
            return out
        end = min(ends)
        raw = bytes(buf[: end + 1])
        del buf[: end + 1]
        if raw.strip():
            out.append(raw)


def mnemonic(raw: bytes) -> str:
    """The command's two letters, upper case ('' when there are none)."""
    text = raw.strip()[:2].decode("ascii", errors="replace").upper()
    return text if len(text) == 2 and text.isalpha() else ""


def parse(raw: bytes) -> Command:
    try:
        text = raw.decode("ascii").strip()
    except UnicodeDecodeError as e:
        raise CommandError("non-ASCII bytes") from e
    name = text[:2].upper()
    if name not in ARITY:
        raise CommandError(f"unknown command {text[:2]!r}")
    rest = text[2:].strip()
    fields = [f.strip() for f in rest.split(",")] if rest else []
    lo, hi = ARITY[name]
    if not lo <= len(fields) <= hi:
        raise CommandError(f"{name} takes {lo}..{hi} parameters, got {len(fields)}")
    args: list[float] = []
    for f in fields:
        try:
            v = float(f)
        except ValueError as e:
            raise CommandError(f"{name}: bad number {f!r}") from e
        if not math.isfinite(v) or abs(v) > 9999.9:
            raise CommandError(f"{name}: number out of range {f!r}")
        args.append(round(v, 1))
    return Command(name, tuple(args))


def format_number(v: float) -> str:
    """``+250.0`` / ``-3.5``: always a sign, one decimal; never ``-0.0``."""
    r = round(float(v), 1)
    if r == 0:
        r = 0.0
    return f"{r:+.1f}"


def format_where(values: Iterable[float]) -> bytes:
    return (",".join(format_number(v) for v in values) + "\r\n").encode("ascii")


def format_error(state: int) -> bytes:
    return f"{int(state)}\r\n".encode("ascii")
