"""An asyncio Feetech STS bus: ping, read, write, sync read and sync write.

The vendor SDK (``scservo_sdk``) is synchronous and blocks its caller (it busy-polls the
port), so it cannot share the daemon's event loop; this is the same protocol on
``SerialLine`` (pyserial-asyncio-fast). The line's lock makes every transaction whole: one
request and its reply, or a sync read and all of its replies, are never interleaved with
another device's on the same bus.

Errors are the drivers' own types, so that a device built on the bus latches them: a
servo that does not answer raises ``DeviceTimeout``, a garbled, truncated or wrongly
addressed reply ``ProtocolError``, a reply whose error byte is set ``ServoError`` (a
``DeviceReportedError``), a lost port ``DeviceDisconnected``. Reads and pings are retried
(``retries``); writes never are, since a lost reply says nothing about whether a goal was
taken, and re-sending a goal after a halt would move the arm again.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable, Iterable, Mapping
from typing import TypeVar

from server.devices.errors import DeviceReportedError, DeviceTimeout, ProtocolError
from server.devices.feetech.config import FeetechBusConfig
from server.devices.feetech.control_table import Register, register
from server.devices.feetech.protocol import (
    BROADCAST_ID,
    MAX_ID,
    Instruction,
    Status,
    describe_error,
    encode_instruction,
    read_status,
)
from server.devices.serial_line import SerialConfig, SerialLine

log = logging.getLogger("graspd.devices.feetech")

T = TypeVar("T")
Gate = Callable[[], None]


class ServoError(DeviceReportedError):
    """A servo answered with error bits set (overload, overheat, voltage...)."""

    def __init__(self, servo_id: int, error: int) -> None:
        super().__init__(f"servo {servo_id} reports {describe_error(error)} ({error:#04x})")
        self.servo_id = servo_id
        self.error = error


def _check_servo(servo_id: int) -> None:
    if not 0 <= servo_id <= MAX_ID:
        raise ValueError(f"servo id {servo_id} outside 0..{MAX_ID}")


def _expect(status: Status, servo_id: int, n_params: int) -> Status:
    if status.servo_id != servo_id:
        raise ProtocolError(f"reply from servo {status.servo_id} to a request to servo {servo_id}")
    if len(status.params) != n_params:
        raise ProtocolError(
            f"servo {servo_id} replied with {len(status.params)} data bytes, want {n_params}"
        )
    return status


def _raise_on_error(status: Status) -> None:
    if status.error:
        raise ServoError(status.servo_id, status.error)


class FeetechBus:
    def __init__(self, config: FeetechBusConfig) -> None:
        self.config = config
        self.line = SerialLine(
            SerialConfig(port=config.port, baudrate=config.baudrate, timeout_s=config.timeout_s)
        )

    @property
    def connected(self) -> bool:
        return self.line.connected

    async def open(self) -> None:
        await self.line.open()

    async def close(self) -> None:
        await self.line.close()

    # -- transactions ------------------------------------------------------------------

    async def _transact(
        self,
        what: str,
        packet: bytes,
        read: Callable[[asyncio.StreamReader], Awaitable[T]],
        *,
        retry: bool,
        gate: Gate | None = None,
    ) -> T:
        attempts = 1 + (self.config.retries if retry else 0)
        for attempt in range(1, attempts + 1):
            try:
                result = await self.line.transact(packet, read, self.config.timeout_s, gate=gate)
                assert result is not None
                return result
            except DeviceTimeout as e:
                if attempt == attempts:
                    raise DeviceTimeout(
                        f"{what}: no reply within {self.config.timeout_s:.3f} s"
                        f" ({attempts} attempt{'s' if attempts > 1 else ''})"
                    ) from e
                log.debug("%s: timeout, attempt %d of %d", what, attempt, attempts)
            except ProtocolError as e:
                if attempt == attempts:
                    raise ProtocolError(f"{what}: {e}") from e
                log.debug("%s: %s, attempt %d of %d", what, e, attempt, attempts)
        raise AssertionError("unreachable")  # pragma: no cover

    async def _send(self, packet: bytes, gate: Gate | None) -> None:
        """A packet that has no reply (broadcast, sync write, action)."""
        await self.line.transact(packet, None, gate=gate)

    def _one_reply(self, servo_id: int, n_params: int) -> Callable[..., Awaitable[Status]]:
        async def _read(reader: asyncio.StreamReader) -> Status:
            return _expect(await read_status(reader), servo_id, n_params)

        return _read

    # -- instructions ------------------------------------------------------------------

    async def ping(self, servo_id: int) -> None:
        """Raise unless the servo answers (DeviceTimeout) without error bits (ServoError)."""
        _check_servo(servo_id)
        packet = encode_instruction(servo_id, Instruction.PING)
        status = await self._transact(
            f"ping servo {servo_id}", packet, self._one_reply(servo_id, 0), retry=True
        )
        _raise_on_error(status)

    async def read_bytes(self, servo_id: int, address: int, length: int) -> bytes:
        _check_servo(servo_id)
        if not 0 <= address <= 0xFF or not 1 <= length <= 0xFF:
            raise ValueError(f"cannot read {length} bytes at address {address}")
        packet = encode_instruction(servo_id, Instruction.READ, bytes((address, length)))
        status = await self._transact(
            f"read servo {servo_id} @{address}+{length}",
            packet,
            self._one_reply(servo_id, length),
            retry=True,
        )
        _raise_on_error(status)
        return status.params

    async def read(self, servo_id: int, reg: str | Register) -> int:
        r = register(reg)
        return r.decode(await self.read_bytes(servo_id, r.address, r.size))

    async def write_bytes(
        self, servo_id: int, address: int, data: bytes, *, gate: Gate | None = None
    ) -> None:
        """Write ``data`` at ``address``; ``servo_id`` may be BROADCAST_ID (no reply then).

        ``gate``: checked under the bus lock just before the bytes go out (motion writes)."""
        if servo_id != BROADCAST_ID:
            _check_servo(servo_id)
        if not 0 <= address <= 0xFF or not data:
            raise ValueError(f"cannot write {len(data)} bytes at address {address}")
        packet = encode_instruction(servo_id, Instruction.WRITE, bytes((address,)) + data)
        if servo_id == BROADCAST_ID:
            await self._send(packet, gate)
            return
        status = await self._transact(
            f"write servo {servo_id} @{address}",
            packet,
            self._one_reply(servo_id, 0),
            retry=False,
            gate=gate,
        )
        _raise_on_error(status)

    async def write(
        self, servo_id: int, reg: str | Register, value: int, *, gate: Gate | None = None
    ) -> None:
        r = self._writable(reg)
        await self.write_bytes(servo_id, r.address, r.encode(value), gate=gate)

    async def reg_write(
        self, servo_id: int, reg: str | Register, value: int, *, gate: Gate | None = None
    ) -> None:
        """Stage a write that takes effect at the next ``action``."""
        _check_servo(servo_id)
        r = self._writable(reg)
        params = bytes((r.address,)) + r.encode(value)
        packet = encode_instruction(servo_id, Instruction.REG_WRITE, params)
        status = await self._transact(
            f"reg write servo {servo_id} {r.name}",
            packet,
            self._one_reply(servo_id, 0),
            retry=False,
            gate=gate,
        )
        _raise_on_error(status)

    async def action(self, *, gate: Gate | None = None) -> None:
        """Broadcast ACTION: every servo applies its staged write at once (no reply)."""
        await self._send(encode_instruction(BROADCAST_ID, Instruction.ACTION), gate)

    async def sync_write(
        self, reg: str | Register, values: Mapping[int, int], *, gate: Gate | None = None
    ) -> None:
        """One broadcast packet setting ``reg`` on each servo to its value (no reply)."""
        r = self._writable(reg)
        if not values:
            raise ValueError("sync write of no servos")
        params = bytearray((r.address, r.size))
        for servo_id, value in values.items():
            _check_servo(servo_id)
            params += bytes((servo_id,)) + r.encode(value)
        packet = encode_instruction(BROADCAST_ID, Instruction.SYNC_WRITE, bytes(params))
        await self._send(packet, gate)

    async def sync_read(self, reg: str | Register, servo_ids: Iterable[int]) -> dict[int, int]:
        """``reg`` of every servo in one request; the replies are read under the same hold
        of the bus. DeviceTimeout names the servos that did not answer."""
        r = register(reg)
        ids = list(servo_ids)
        if not ids or len(set(ids)) != len(ids):
            raise ValueError(f"sync read needs distinct servo ids, got {ids}")
        for servo_id in ids:
            _check_servo(servo_id)
        packet = encode_instruction(
            BROADCAST_ID, Instruction.SYNC_READ, bytes((r.address, r.size, *ids))
        )
        got: dict[int, Status] = {}

        async def _read(reader: asyncio.StreamReader) -> dict[int, Status]:
            got.clear()  # a retry starts afresh
            while len(got) < len(ids):
                status = await read_status(reader)
                if status.servo_id not in ids or status.servo_id in got:
                    raise ProtocolError(f"sync read: unexpected reply from servo {status.servo_id}")
                got[status.servo_id] = _expect(status, status.servo_id, r.size)
            return dict(got)

        try:
            replies = await self._transact(f"sync read {r.name}", packet, _read, retry=True)
        except DeviceTimeout as e:
            missing = [i for i in ids if i not in got]
            raise DeviceTimeout(f"{e}; no answer from servo(s) {missing}") from e
        for servo_id in ids:
            _raise_on_error(replies[servo_id])
        return {servo_id: r.decode(replies[servo_id].params) for servo_id in ids}

    @staticmethod
    def _writable(reg: str | Register) -> Register:
        r = register(reg)
        if not r.writable:
            raise ValueError(f"{r.name} is read-only")
        return r
