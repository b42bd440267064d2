"""Driver of the ISEL camera stand: three linear stepper axes behind an ISEL CNC controller.

Axes: ISEL x (bit 1) is the left camera's carriage (``left_mm``), y (bit 2) the right
camera's (``right_mm``), z (bit 4) the vertical axis (``height_mm``, counted upward). All are
millimetres from the axis's reference switch, 100 steps per mm; travel 0–315, 0–315, 0–800.
The controller has no absolute sensors, so homing is its reference run.

How the protocol is used (one reply character per command, ``0`` the handshake):

- connect: open the port, ``@07`` (initialise 3 axes);
- home: ``@0d v,v,v`` (reference speeds), then ``@0R7`` (z, x, y to their switches; the
  reply comes when all have arrived, hence a timeout derived from travel and speed);
- ``move_to``: ``@0M`` absolute, ``move_by``: ``@0A`` relative, 6 numbers (steps, speed per
  axis). The ``0`` comes when the motion has finished (``move_timeout_s``). Each move reads
  ``@0P`` first (axes not commanded keep their place, offsets start from the truth) and after.
- poll: ``@0P`` (``0`` + 6 hex digits per axis, 24-bit two's complement).
- halt: the break character 0xFD, sent ahead of the move in flight. That move then replies
  ``F``; after our own halt this is "stopped as asked", the move returns normally and the
  caller reads ``position()``. A halt also cancels a move that has not been sent yet.
- every move passes the device's gate as it is written; a relative move is resolved from
  the position read under the motion lock, so moves given at once are clipped one after
  the other, never all from the same start.
- a known error code raises ``DeviceReportedError`` with its meaning (``2`` and ``R`` also
  mark the stand unhomed, so that a reset re-references it); any other reply
  ``ProtocolError``; no reply ``DeviceTimeout``.
"""

from __future__ import annotations

import asyncio
import logging
import math
import re

from server.devices.base import CommandResult, Gate
from server.devices.errors import DeviceReportedError, LimitError, ProtocolError
from server.devices.events import EventBus
from server.devices.serial_line import Reader, SerialLine, read_exactly
from server.devices.stand.base import AXIS_NAMES, StandBase
from server.devices.stand.isel.config import StandConfig

log = logging.getLogger("graspd.devices")

STEPS_PER_MM = 100
BREAK = b"\xfd"
OK = b"0"
STOPPED = b"F"

ERROR_MEANINGS: dict[bytes, str] = {
    b"1": "number or character error",
    b"2": "limit switch tripped (axes need a new reference run)",
    b"3": "wrong axis count",
    b"4": "axis not defined or controller not initialised",
    b"5": "syntax error",
    b"7": "wrong parameter count",
    b"9": "system error",
    b"D": "speed out of range",
    b"F": "stopped by the user",
    b"R": "reference error (axis not referenced)",
}

_HEX18 = re.compile(rb"[0-9A-Fa-f]{18}")


def _handshake_reader() -> Reader[bytes]:
    async def _read(reader: asyncio.StreamReader) -> bytes:
        b = await read_exactly(1)(reader)
        # Raised inside the reader so that the line flushes the rest of a garbled reply.
        if b != OK and b not in ERROR_MEANINGS:
            raise ProtocolError(f"unexpected reply byte {b!r}")
        return b

    return _read


def _position_reader() -> Reader[bytes]:
    async def _read(reader: asyncio.StreamReader) -> bytes:
        first = await read_exactly(1)(reader)
        if first in ERROR_MEANINGS:
            return first
        if first != OK:
            raise ProtocolError(f"unexpected position reply byte {first!r}")
        rest = await read_exactly(18)(reader)
        if not _HEX18.fullmatch(rest):
            raise ProtocolError(f"position reply is not 18 hex digits: {rest!r}")
        return first + rest

    return _read


def _from_24bit(digits: bytes) -> int:
    v = int(digits, 16)
    return v - (1 << 24) if v & 0x800000 else v


class IselStand(StandBase):
    def __init__(self, name: str, config: StandConfig, bus: EventBus | None = None) -> None:
        super().__init__(name, bus, config.poll_interval_s)
        self.config = config
        self.line = SerialLine(config.serial)
        self._steps: list[int] | None = None
        self._halt_gen = 0  # bumped by every halt; a move compares it to know it was halted

    # -- what callers see -------------------------------------------------------------------

    def axes_mm(self) -> dict[str, float | None]:
        if self._steps is None:
            return dict.fromkeys(AXIS_NAMES)
        return {n: s / STEPS_PER_MM for n, s in zip(AXIS_NAMES, self._steps, strict=True)}

    def info(self) -> dict[str, object]:
        return {
            "steps_per_mm": STEPS_PER_MM,
            "travel_mm": dict(zip(AXIS_NAMES, self.config.travel_mm, strict=True)),
        }

    async def move_to(
        self,
        left_mm: float | None = None,
        right_mm: float | None = None,
        height_mm: float | None = None,
    ) -> CommandResult:
        return await self._move_axes(self._requested(left_mm, right_mm, height_mm), relative=False)

    async def move_by(
        self,
        left_mm: float | None = None,
        right_mm: float | None = None,
        height_mm: float | None = None,
    ) -> CommandResult:
        return await self._move_axes(self._requested(left_mm, right_mm, height_mm), relative=True)

    async def _move_axes(self, requested: dict[str, float], relative: bool) -> CommandResult:
        """Clip each requested axis to its travel and send one move: ``M`` to absolute step
        targets, or ``A`` by relative steps (``requested`` and ``sent`` are then deltas)."""
        sent: dict[str, float] = {}
        clipped: list[str] = []
        async with self.motion() as gate:
            gen = self._halt_gen
            current = await self._read_position()
            steps = [0, 0, 0] if relative else list(current)
            for i, name in enumerate(AXIS_NAMES):
                if name in requested:
                    base = current[i] / STEPS_PER_MM if relative else 0.0
                    target = base + requested[name]
                    mm = self._clip(i, target)
                    if mm != target:
                        clipped.append(name)
                    steps[i] = round(mm * STEPS_PER_MM) - (current[i] if relative else 0)
                    sent[name] = steps[i] / STEPS_PER_MM
            interrupted = await self._move("A" if relative else "M", steps, gen, gate)
        return CommandResult(
            requested, sent, clipped, interrupted=interrupted, reached=self.position()
        )

    # -- Device --------------------------------------------------------------------------------

    async def _connect(self) -> None:
        await self.line.close()
        self._steps = None  # a new connection may be a power-cycled controller
        await self.line.open()
        await self._command("@07", self.config.timeout_s)

    async def _disconnect(self) -> None:
        await self.line.close()

    async def _home(self) -> None:
        v = self._speed(self.config.reference_speed_mm_s)
        await self._command(f"@0d{v},{v},{v}", self.config.timeout_s)
        # z, x and y run one after another, each at most its whole travel.
        worst = sum(self.config.travel_mm) / self.config.reference_speed_mm_s
        await self._command("@0R7", 1.5 * worst + self.config.timeout_s, self.homing_gate)
        await self._read_position()

    async def _poll(self) -> bool:
        # The controller answers only between motions, so a read never sees one running.
        await self._read_position()
        return False

    async def _halt(self) -> None:
        self._halt_gen += 1
        self.line.send_urgent(BREAK)

    # -- protocol ----------------------------------------------------------------------------

    def _requested(self, *values: float | None) -> dict[str, float]:
        requested = {n: float(v) for n, v in zip(AXIS_NAMES, values, strict=True) if v is not None}
        bad = [n for n, v in requested.items() if not math.isfinite(v)]
        if bad:
            raise LimitError(f"{self.name}: {', '.join(bad)} must be a finite number")
        return requested

    def _clip(self, axis: int, mm: float) -> float:
        return min(max(mm, 0.0), self.config.travel_mm[axis])

    @staticmethod
    def _speed(mm_s: float) -> int:
        return round(mm_s * STEPS_PER_MM)

    async def _transact(
        self, command: str, timeout: float, reader: Reader[bytes], gate: Gate | None = None
    ) -> bytes:
        check = gate.check if gate is not None else None
        reply = await self.line.transact(
            command.encode("ascii") + b"\r", reader, timeout, gate=check
        )
        assert reply is not None
        return reply

    def _check(self, command: str, reply: bytes) -> None:
        if reply == OK:
            return
        if reply in (b"2", b"R"):
            self.homed = False  # the controller no longer trusts its counters
        meaning = ERROR_MEANINGS.get(reply, "unknown")
        raise DeviceReportedError(
            f"{self.name}: {command} answered {reply.decode('latin-1')!r} ({meaning})"
        )

    async def _command(self, command: str, timeout: float, gate: Gate | None = None) -> None:
        reply = await self._transact(command, timeout, _handshake_reader(), gate)
        self._check(command, reply)

    async def _read_position(self) -> list[int]:
        reply = await self._transact("@0P", self.config.timeout_s, _position_reader())
        self._check("@0P", reply[:1])
        self._steps = [_from_24bit(reply[1 + 6 * i : 7 + 6 * i]) for i in range(3)]
        return list(self._steps)

    async def _move(self, letter: str, steps: list[int], gen: int, gate: Gate) -> bool:
        """Send one move and wait for its handshake; True if a halt cut it short."""
        v = self._speed(self.config.speed_mm_s)
        command = f"@0{letter}" + ",".join(f"{s},{v}" for s in steps)
        reply = await self._transact(command, self.config.move_timeout_s, _handshake_reader(), gate)
        interrupted = reply == STOPPED and self._halt_gen != gen
        if interrupted:
            log.info("device=%s move stopped by a halt", self.name)
        else:
            self._check(command, reply)
        await self._read_position()
        return interrupted
