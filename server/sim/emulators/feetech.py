"""Emulator of a Feetech STS bus: one pseudo-terminal, many STS3215 servos, byte for byte.

Self-contained on purpose: it frames packets itself (header and length, not a delimiter, so
``SerialEmulator``'s command-per-delimiter split does not fit) and shares no packet code
with ``server.devices.feetech``, so that a mistake there cannot be mirrored here; the
vendor's SDK is the judge of both (``tests/test_feetech_conformance.py``).

What a servo does with a packet, as chosen here where Feetech's manual is loose:

- a packet with a wrong checksum, a bad length or an id of 0xFF is dropped unanswered (and
  counted in ``rejected``); bytes before a header are skipped; a partial packet left
  waiting more than ``INTERBYTE_TIMEOUT_S`` is discarded, as a servo's receiver times out;
- PING, READ, WRITE and REG WRITE to one id are answered by that servo; to the broadcast id
  0xFE they are executed by every servo (except READ) and answered by none;
- SYNC WRITE and ACTION are never answered; SYNC READ is answered by each listed servo
  present, in the order of the list; an unknown instruction is ignored;
- ``status_level`` (address 8) 0: a servo answers only PING and READ.

Fault switches: ``faults`` for the whole bus, applied to each packet, and one per servo
(``servo(i).faults``), applied to that servo's part of each packet that addresses it:

- ``no_answer``: not executed, not answered;
- ``garbage``: not executed; random bytes instead of the reply;
- ``delay``: executed and answered ``delay_s`` wall seconds late;
- ``error``: not executed; answered with ``error_bits`` (overload by default) set;
- ``bad_checksum`` / ``wrong_id``: executed, but the reply's checksum (or id) is wrong, as
  a reply corrupted on the wire;
- ``disconnect``: for the bus, the pty is hung up (with a count it comes back on a fresh pty
  at the same path at once, without one when the switch is cleared); for a servo, a power
  cut: unanswered while the switch holds, and its RAM (torque, staged write) is lost.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import random
import time
from collections.abc import Callable, Iterable
from pathlib import Path

from server.sim.backend import Backend
from server.sim.clock import SimClock
from server.sim.emulators.feetech_servo import Servo
from server.sim.faults import SERIAL_MODES, Fault, FaultSwitch
from server.sim.kinematic import as_backend
from server.sim.link import PtyLink
from server.sim.motion import Move

log = logging.getLogger(__name__)

FEETECH_MODES = (*SERIAL_MODES, "bad_checksum", "wrong_id")
BROADCAST = 0xFE
PING, READ, WRITE, REG_WRITE, ACTION, SYNC_READ, SYNC_WRITE = 1, 2, 3, 4, 5, 0x82, 0x83
INTERBYTE_TIMEOUT_S = 0.1
OVERLOAD = 0x20

Run = Callable[[Servo], bytes]
"""What an instruction does to one servo; returns the reply's data."""


def _checksum(body: bytes) -> int:
    return ~sum(body) & 0xFF


def _reader(address: int, length: int) -> Run:
    return lambda s: s.read(address, length)


def _writer(address: int, data: bytes, starts: list[Move] | None = None) -> Run:
    def run(s: Servo) -> bytes:
        s.write(address, data, starts)
        return b""

    return run


def split_packets(buf: bytearray) -> tuple[list[bytes], int]:
    """Remove every complete packet from ``buf``; also return how many were rejected."""
    packets: list[bytes] = []
    rejected = 0
    while True:
        start = buf.find(b"\xff\xff")
        if start < 0:
            # Keep a trailing FF: it may be the first half of the next header.
            del buf[: len(buf) - 1 if buf.endswith(b"\xff") else len(buf)]
            return packets, rejected
        del buf[:start]
        if len(buf) < 4:
            return packets, rejected
        if buf[2] == 0xFF:  # a third header byte: slide by one
            del buf[0]
            continue
        length = buf[3]
        if length < 2:
            rejected += 1
            del buf[:2]
            continue
        if len(buf) < length + 4:
            return packets, rejected
        frame = bytes(buf[: length + 4])
        if frame[-1] != _checksum(frame[2:-1]):
            rejected += 1
            del buf[:2]  # resynchronise on the next header
            continue
        del buf[: length + 4]
        packets.append(frame)


class FeetechBusEmulator:
    name = "feetech"

    def __init__(
        self,
        world: Backend | SimClock,
        ids: Iterable[int] = range(1, 11),
        *,
        positions: dict[int, int] | None = None,
        seed: int = 0,
        joints: dict[int, str] | None = None,
    ) -> None:
        """``world``: the rig's backend (the servos turn its joints, named by ``joints`` or
        ``servo<id>``), or a clock for a bus of its own."""
        self.backend = as_backend(world)
        self.clock = self.backend.clock
        positions = positions or {}
        joints = joints or {}
        self.servos: dict[int, Servo] = {}
        self.servo_faults: dict[int, FaultSwitch] = {}
        for i in ids:
            if not 0 <= i <= 0xFD:
                raise ValueError(f"servo id {i} outside 0..253")
            self.servos[i] = Servo(i, self.backend, positions.get(i, 2048), joints.get(i))
            self.servo_faults[i] = FaultSwitch(FEETECH_MODES)
        self.faults = FaultSwitch(FEETECH_MODES)
        self.error_bits = OVERLOAD
        """What the ``error`` fault reports."""
        self.packets_seen = 0
        self.rejected = 0
        self._rng = random.Random(seed)
        self._buf = bytearray()
        self._last_rx = 0.0
        self._link: PtyLink | None = None
        self._task: asyncio.Task[None] | None = None
        self._powered_off: set[int] = set()

    def servo(self, servo_id: int) -> Servo:
        return self.servos[servo_id]

    # -- running -------------------------------------------------------------------------

    async def start(self, path: str | Path) -> str:
        self._link = PtyLink(path)
        self._link.open()
        self._task = asyncio.create_task(self._serve(), name=f"{self.name}-bus")
        return str(self._link.path)

    @property
    def path(self) -> str:
        assert self._link is not None
        return str(self._link.path)

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        if self._link is not None:
            self._link.remove()

    async def _serve(self) -> None:
        assert self._link is not None
        while True:
            chunk = await self._link.read()
            if not chunk:
                await asyncio.sleep(0.01)
                continue
            now = time.monotonic()
            if self._buf and now - self._last_rx > INTERBYTE_TIMEOUT_S:
                self._buf.clear()  # the rest of that packet never came
            self._last_rx = now
            self._buf.extend(chunk)
            packets, rejected = split_packets(self._buf)
            self.rejected += rejected
            for packet in packets:
                try:
                    await self._on_packet(packet)
                except Exception:  # an emulator bug must not kill the bus
                    log.exception("%s: error handling %s", self.name, packet.hex(" "))

    async def _on_packet(self, packet: bytes) -> None:
        assert self._link is not None
        self.packets_seen += 1
        fault = self.faults.take()
        mode = fault.mode if fault is not None else None
        if mode == "no_answer":
            return
        if mode == "disconnect":
            assert fault is not None
            await self._drop(until_cleared=fault.count is None)
            return
        if mode == "delay":
            assert fault is not None
            await asyncio.sleep(fault.delay_s)
        if mode == "garbage":
            self._link.write(self._garbage())
            return
        reply = await self._execute(packet, bus_fault=mode)
        if reply:
            self._link.write(reply)

    async def _drop(self, until_cleared: bool) -> None:
        assert self._link is not None
        self._link.close()
        self._buf.clear()
        while until_cleared and self.faults.active is not None:
            await asyncio.sleep(0.05)
        self._link.open()

    def _garbage(self) -> bytes:
        return bytes(self._rng.choice(b"#%&?~\x00\x7f\xff\x13Qz") for _ in range(7))

    # -- one packet ----------------------------------------------------------------------

    async def _execute(self, packet: bytes, bus_fault: str | None) -> bytes:
        target, instr, params = packet[2], packet[4], packet[5:-1]
        if instr == SYNC_READ:
            if target != BROADCAST or len(params) < 3:
                return b""
            address, length = params[0], params[1]
            out = bytearray()
            for servo_id in params[2:]:
                out += await self._serve_one(servo_id, bus_fault, _reader(address, length))
            return bytes(out)
        if instr == SYNC_WRITE:
            if target != BROADCAST or len(params) < 2 or params[1] == 0:
                return b""
            address, length = params[0], params[1]
            step = length + 1
            starts: list[Move] = []  # the servos start at one instant, as on the wire
            for k in range(0, len(params) - 2 - step + 1, step):
                chunk = params[2 + k : 2 + k + step]
                write = _writer(address, bytes(chunk[1:]), starts)
                await self._serve_one(chunk[0], bus_fault, write, silent=True)
            if starts:
                self.backend.move(starts)
            return b""
        if instr == ACTION:
            ids = list(self.servos) if target == BROADCAST else [target]
            for servo_id in ids:
                await self._serve_one(servo_id, bus_fault, self._action, silent=True)
            return b""
        run = self._instruction(instr, params)
        if run is None:
            return b""
        if target == BROADCAST:
            if instr != READ:
                for servo_id in list(self.servos):
                    await self._serve_one(servo_id, bus_fault, run, silent=True)
            return b""
        return await self._serve_one(target, bus_fault, run, answers=instr in (PING, READ))

    @staticmethod
    def _action(servo: Servo) -> bytes:
        if servo.staged is not None:
            address, data = servo.staged
            servo.staged = None
            servo.write(address, data)
        return b""

    @staticmethod
    def _instruction(instr: int, params: bytes) -> Run | None:
        """What ``instr`` does to one servo, or None for a packet a servo ignores."""
        if instr == PING and not params:
            return lambda s: b""
        if instr == READ and len(params) == 2:
            return _reader(params[0], params[1])
        if instr == WRITE and len(params) >= 2:
            return _writer(params[0], bytes(params[1:]))
        if instr == REG_WRITE and len(params) >= 2:

            def stage(s: Servo) -> bytes:
                s.staged = (params[0], bytes(params[1:]))
                return b""

            return stage
        return None

    async def _serve_one(
        self,
        servo_id: int,
        bus_fault: str | None,
        run: Run,
        *,
        silent: bool = False,
        answers: bool = True,
    ) -> bytes:
        """Apply the servo's fault switch, run ``run`` on it; return its status packet."""
        servo = self.servos.get(servo_id)
        if servo is None:
            return b""
        switch = self.servo_faults[servo_id]
        fault = switch.take()
        if self._power(servo_id, servo, switch, fault):
            return b""
        mode = fault.mode if fault is not None else bus_fault
        if mode == "no_answer":
            return b""
        if mode == "garbage":
            return b"" if silent else self._garbage()
        if mode == "error":
            return b"" if silent else self._status(servo_id, self.error_bits | servo.alarm, b"")
        if mode == "delay" and fault is not None:
            await asyncio.sleep(fault.delay_s)
        data = run(servo)
        quiet = servo.table[8] == 0 and not answers
        if silent or quiet:
            return b""
        reply_id = servo_id + 1 if mode == "wrong_id" else servo_id
        return self._status(reply_id, servo.alarm, data, corrupt=mode == "bad_checksum")

    def _power(self, servo_id: int, servo: Servo, switch: FaultSwitch, fault: Fault | None) -> bool:
        """A servo-level ``disconnect``: True while it is off the bus."""
        if fault is not None and fault.mode == "disconnect":
            if servo_id not in self._powered_off:
                servo.power_cycle()
                self._powered_off.add(servo_id)
            return True
        active = switch.active
        if servo_id in self._powered_off and (active is None or active.mode != "disconnect"):
            self._powered_off.discard(servo_id)
        return False

    @staticmethod
    def _status(servo_id: int, error: int, data: bytes, *, corrupt: bool = False) -> bytes:
        body = bytes((servo_id & 0xFF, len(data) + 2, error & 0x7F)) + data
        chk = _checksum(body) ^ (0x5A if corrupt else 0)
        return b"\xff\xff" + body + bytes((chk,))
