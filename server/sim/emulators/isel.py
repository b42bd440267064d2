"""Emulator of the ISEL camera stand: three linear stepper axes behind an ISEL CNC controller.

Axes (ISEL bit, what it carries, travel):

- x (bit 1): the left camera's horizontal carriage, 0–315 mm;
- y (bit 2): the right camera's horizontal carriage, 0–315 mm;
- z (bit 4): the vertical axis, 0–800 mm, counted upward from its lowest position.

100 steps per mm. Each axis's reference switch sits at its 0 end (ISEL puts it on the motor
side; positive moves run away from the motor). There are no absolute sensors: at power-up the
position counter reads 0 wherever the carriages happen to be (``start_mm``), and every axis
must be referenced before it moves (a move before replies ``R``). A dropped connection is
treated as a power cycle of the controller (``on_disconnect``): it needs ``@07`` and a new
reference run.

Protocol (parsing in ``isel_protocol``), one reply character per command:

- ``@07`` initialise; every other command before it replies ``4``.
- ``@0R<mask>`` reference run, axes in the hardware's order z, x, y, each at its reference
  speed (``@0d``) to its 0 switch; the counter is then 0. ``0`` when all have finished.
- ``@0A`` / ``@0M`` move with 6 numbers (steps, speed per axis) or 8 (docs/rig.md's trailing
  ``,0,30``): the 4th pair is ISEL's second z slot, a further relative z move done after the
  first part for ``@0A``, ignored (but checked) for ``@0M``. The axes run simultaneously, each
  at its own speed, with a fixed ramp. ``0`` only when the motion has finished.
- Limits like the hardware: a target outside the travel does run, and every axis stops when
  the first limit switch trips; the reply is ``2`` and the controller needs a new reference
  run (its counter is no longer trusted).
- ``@0P``: ``0`` + 6 hex digits per axis (x y z), 24-bit two's complement counters.
- ``@0n<mask>``: virtual zero, the current position becomes counter 0 for those axes.
- Stop: the ISEL break character 0xFD, executed on arrival (``immediate``). It halts every
  axis at once; the pending move or reference run replies ``F``. The break itself replies
  nothing, so a driver never has to tell two replies apart; while idle it does nothing.

World model: ``axes_mm()`` are the true carriage positions from the reference switches.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable, Callable

import numpy as np

from server.sim.backend import Backend
from server.sim.clock import SimClock
from server.sim.emulators.base import SerialEmulator
from server.sim.emulators.isel_protocol import (
    BREAK,
    Command,
    ErrorCode,
    IselError,
    axis_mask,
    check_speeds,
    format_position,
    parse,
)
from server.sim.motion import Axis, Move

STEPS_PER_MM = 100
TRAVEL_MM = (315.0, 315.0, 800.0)
ACCEL_MM_S2 = 200.0  # the controller's fixed ramp
DEFAULT_REFERENCE_SPEED = 2000  # steps/s, until @0d sets others
REFERENCE_ORDER = (2, 0, 1)  # z first, then x, then y, as ISEL runs @0R7
RECEIVED_KEPT = 10_000  # bounded: a simulated day of polling must not grow memory


class IselEmulator(SerialEmulator):
    name = "stand"

    def __init__(
        self,
        world: Backend | SimClock,
        seed: int | np.random.SeedSequence = 0,
        *,
        start_mm: tuple[float, float, float] = (100.0, 100.0, 300.0),
        unit: str | None = None,
    ) -> None:
        super().__init__(world, seed, unit)
        self.axes: list[Axis] = [
            self.world.joint(f"{self.unit}.{n}", p) for n, p in zip("xyz", start_mm, strict=True)
        ]
        """x left, y right, z vertical; positions in mm from the reference switches."""
        self.received: list[bytes] = []  # the last commands executed, for tests
        self._epoch = 0  # bumped by a power cycle: a reply from before it is lost
        self._stop_event = asyncio.Event()
        self._motion_active = False
        self._stop_next = False
        self._power_up()

    # -- world model ---------------------------------------------------------------------

    def axes_mm(self) -> tuple[float, float, float]:
        x, y, z = (a.position() for a in self.axes)
        return (x, y, z)

    def displace_to(self, axis: int, mm: float) -> None:
        """Push a carriage by hand to ``mm``, behind the controller's back: a stepper has no
        encoder, so the step counter (what ``@0P`` reports) keeps its value."""
        before = self._phys_steps(axis)
        self.axes[axis].set_position(mm)
        self._offset[axis] += self._phys_steps(axis) - before

    @property
    def referenced(self) -> tuple[bool, bool, bool]:
        x, y, z = self._referenced
        return (x, y, z)

    # -- controller state ----------------------------------------------------------------

    def _power_up(self) -> None:
        for a in self.axes:
            a.halt()
        self._initialised = False
        self._referenced = [False, False, False]
        # The counter starts at 0 wherever the carriage is.
        self._offset = [self._phys_steps(i) for i in range(3)]
        self._ref_speed = [DEFAULT_REFERENCE_SPEED] * 3

    def _phys_steps(self, i: int) -> int:
        return round(self.axes[i].position() * STEPS_PER_MM)

    def _counter(self, i: int) -> int:
        return self._phys_steps(i) - self._offset[i]

    def on_disconnect(self) -> None:
        self._epoch += 1
        self._stop_event.set()  # wake a pending move; its reply is dropped (epoch)
        self._power_up()

    # -- SerialEmulator ------------------------------------------------------------------

    def split(self, buf: bytearray) -> list[bytes]:
        out: list[bytes] = []
        while True:
            ends = [i for i in (buf.find(b"\r"), buf.find(b"\n"), buf.find(BREAK)) if i >= 0]
            if not ends:
                return out
            i = min(ends)
            if buf[i] == BREAK[0]:
                # A break acts wherever it falls, even inside a half-sent line.
                del buf[i]
                out.append(BREAK)
                continue
            line = bytes(buf[: i + 1])
            del buf[: i + 1]
            if line.strip(b"\r\n"):  # the LF of a CR LF is no command
                out.append(line)

    def immediate(self, raw: bytes) -> bool:
        return raw == BREAK

    def error_reply(self, raw: bytes) -> bytes | None:
        return None if raw == BREAK else ErrorCode.SYSTEM.value

    async def handle(self, raw: bytes) -> bytes | None:
        if raw == BREAK:
            self._break()
            return None
        self.received.append(raw)
        del self.received[:-RECEIVED_KEPT]
        stop_next, self._stop_next = self._stop_next, False
        epoch = self._epoch
        try:
            cmd = parse(raw)
            if cmd is None:
                return None
            reply = await self._execute(cmd, stop_next)
        except IselError as e:
            reply = e.code.value
        return reply if epoch == self._epoch else None

    def _break(self) -> None:
        for a in self.axes:
            a.halt()
        if self._motion_active:
            self._stop_event.set()
        elif not self._commands.empty():
            # The move was sent but has not started yet: it must not run either.
            self._stop_next = True

    # -- commands ------------------------------------------------------------------------

    async def _execute(self, cmd: Command, stop_next: bool) -> bytes:
        if cmd.letter == "init":
            if cmd.args[0] != 7:
                raise IselError(ErrorCode.AXIS_COUNT)
            self._initialised = True
            return ErrorCode.OK.value
        if not self._initialised:
            raise IselError(ErrorCode.NO_AXIS)
        if cmd.letter == "P":
            return format_position([self._counter(i) for i in range(3)])
        if cmd.letter == "d":
            check_speeds(list(cmd.args))
            self._ref_speed = list(cmd.args)
            return ErrorCode.OK.value
        if cmd.letter == "n":
            for i in axis_mask(cmd.args[0]):
                self._offset[i] = self._phys_steps(i)
            return ErrorCode.OK.value
        if cmd.letter == "R":
            axes = axis_mask(cmd.args[0])
            return await self._motion(lambda: self._reference(axes), stop_next)
        return await self._motion(lambda: self._move(cmd), stop_next)

    async def _motion(self, run: Callable[[], Awaitable[bytes]], stop: bool) -> bytes:
        if stop:
            return ErrorCode.USER_STOP.value
        self._stop_event.clear()
        self._motion_active = True
        try:
            return await run()
        finally:
            self._motion_active = False

    async def _wait(self, remaining: Callable[[], float]) -> bool:
        """Wait until ``remaining()`` device seconds reach 0; True if a break came first."""
        while True:
            if self._stop_event.is_set():
                return True
            left = remaining()
            if left <= 0:
                return False
            wall = self.clock.wall_seconds(left)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._stop_event.wait(), max(wall, 0.001))

    async def _reference(self, axes: list[int]) -> bytes:
        for i in REFERENCE_ORDER:
            if i not in axes:
                continue
            self._referenced[i] = False
            axis = self.axes[i]
            axis.move_to(0.0, self._ref_speed[i] / STEPS_PER_MM, ACCEL_MM_S2)
            if await self._wait(axis.remaining):
                return ErrorCode.USER_STOP.value
            axis.set_position(0.0)
            self._offset[i] = 0
            self._referenced[i] = True
        return ErrorCode.OK.value

    async def _move(self, cmd: Command) -> bytes:
        a = cmd.args
        check_speeds(list(a[1::2]))
        if not all(self._referenced):
            raise IselError(ErrorCode.REFERENCE)
        relative = cmd.letter == "A"
        targets = {}
        for i in range(3):
            steps, speed = a[2 * i], a[2 * i + 1]
            counter = self._counter(i) + steps if relative else steps
            targets[i] = ((counter + self._offset[i]) / STEPS_PER_MM, speed / STEPS_PER_MM)
        reply = await self._segment(targets)
        if reply == ErrorCode.OK.value and relative and len(a) == 8 and a[6] != 0:
            z = self.axes[2].position() + a[6] / STEPS_PER_MM
            reply = await self._segment({2: (z, a[7] / STEPS_PER_MM)})
        return reply

    async def _segment(self, targets: dict[int, tuple[float, float]]) -> bytes:
        """Run the axes to their targets (mm, mm/s) together; stop all at a limit switch."""
        tripping, moves = [], []
        for i, (target, speed) in targets.items():
            edge = min(max(target, 0.0), TRAVEL_MM[i])
            if edge != target:
                tripping.append(i)
            moves.append(Move(self.axes[i], edge, speed, ACCEL_MM_S2))
        self.world.move(moves)
        moved = [self.axes[i] for i in targets]
        if tripping:
            hit = [self.axes[i] for i in tripping]
            stopped = await self._wait(lambda: min(ax.remaining() for ax in hit))
        else:
            stopped = await self._wait(lambda: max(ax.remaining() for ax in moved))
        if stopped:
            return ErrorCode.USER_STOP.value
        if tripping:
            for ax in self.axes:
                ax.halt()  # the first switch stops the whole machine
            self._referenced = [False, False, False]
            return ErrorCode.LIMIT.value
        return ErrorCode.OK.value
