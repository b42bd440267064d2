"""Test helpers for the Feetech bus: a running emulator, and two clients that speak to it.

``SdkClient`` is the vendor's SDK (synchronous, so run in a thread beside the emulator's
event loop); ``BusClient`` is our ``FeetechBus``. Both raise ``BusFailure`` naming what
went wrong, so the conformance tests read the same for either.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Iterable
from pathlib import Path
from typing import Any

import scservo_sdk as scs

from server.devices.errors import DeviceError
from server.devices.feetech.bus import FeetechBus
from server.devices.feetech.config import FeetechBusConfig
from server.sim.clock import SimClock
from server.sim.emulators.feetech import FeetechBusEmulator

IDS = list(range(1, 11))
START = {i: 1000 + 100 * i for i in IDS}
"""Each servo's power-up position, distinct so that a reply cannot pass for another's."""


class BusFailure(Exception):
    """A client-neutral failure: ``kind`` is timeout, corrupt or servo_error."""

    def __init__(self, kind: str, detail: str) -> None:
        super().__init__(f"{kind}: {detail}")
        self.kind = kind


@contextlib.asynccontextmanager
async def running_bus(
    path: Path, time_scale: float = 0.0, ids: Iterable[int] = IDS
) -> AsyncIterator[FeetechBusEmulator]:
    ids = list(ids)
    positions = {i: START.get(i, 2048) for i in ids}
    emu = FeetechBusEmulator(SimClock(time_scale), ids, positions=positions)
    await emu.start(path)
    try:
        yield emu
    finally:
        await emu.close()


SDK_LATENCY_MS = 250.0


class _PatientPort(scs.PortHandler):  # type: ignore[misc]
    """The SDK's port with a longer reply allowance. The SDK waits 50 ms (its
    ``LATENCY_TIMER``) plus the bytes' time; here the emulator shares a loaded host and the
    GIL with the SDK's busy-polling thread, and now and then answers later than that."""

    def setPacketTimeout(self, packet_length: int) -> None:  # the SDK's name
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = self.tx_time_per_byte * (packet_length + 3) + SDK_LATENCY_MS


class SdkClient:
    name = "sdk"

    def __init__(self, path: str) -> None:
        self.port = _PatientPort(path)
        if not self.port.openPort() or not self.port.setBaudRate(1_000_000):
            raise RuntimeError(f"the SDK cannot open {path}")
        self.ph = scs.sms_sts(self.port)

    async def close(self) -> None:
        self.port.closePort()

    def _check(self, result: int, error: int = 0) -> None:
        if result == scs.COMM_RX_TIMEOUT:
            raise BusFailure("timeout", self.ph.getTxRxResult(result))
        if result != scs.COMM_SUCCESS:
            raise BusFailure("corrupt", self.ph.getTxRxResult(result))
        if error:
            raise BusFailure("servo_error", self.ph.getRxPacketError(error))

    async def _call(self, fn: Any, *args: Any) -> Any:
        return await asyncio.to_thread(fn, *args)

    async def ping(self, servo_id: int) -> int:
        model, result, error = await self._call(self.ph.ping, servo_id)
        self._check(result, error)
        return int(model)

    async def read(self, servo_id: int, address: int, size: int) -> int:
        fn = {1: self.ph.read1ByteTxRx, 2: self.ph.read2ByteTxRx}[size]
        value, result, error = await self._call(fn, servo_id, address)
        self._check(result, error)
        return int(value)

    async def write(self, servo_id: int, address: int, size: int, value: int) -> None:
        fn = {1: self.ph.write1ByteTxRx, 2: self.ph.write2ByteTxRx}[size]
        result, error = await self._call(fn, servo_id, address, value)
        self._check(result, error)

    async def sync_read_positions(self, ids: list[int]) -> dict[int, int]:
        def run() -> dict[int, int]:
            group = scs.GroupSyncRead(self.ph, scs.SMS_STS_PRESENT_POSITION_L, 2)
            for i in ids:
                group.addParam(i)
            self._check(group.txRxPacket())
            out = {}
            for i in ids:
                ok, error = group.isAvailable(i, scs.SMS_STS_PRESENT_POSITION_L, 2)
                if not ok:
                    raise BusFailure("timeout", f"no data from servo {i}")
                self._check(scs.COMM_SUCCESS, error)
                out[i] = group.getData(i, scs.SMS_STS_PRESENT_POSITION_L, 2)
            return out

        return await asyncio.to_thread(run)

    async def sync_write_goals(self, goals: dict[int, int]) -> None:
        def run() -> None:
            group = scs.GroupSyncWrite(self.ph, scs.SMS_STS_GOAL_POSITION_L, 2)
            for i, goal in goals.items():
                group.addParam(i, [self.ph.scs_lobyte(goal), self.ph.scs_hibyte(goal)])
            self._check(group.txPacket())

        await asyncio.to_thread(run)


class BusClient:
    name = "ours"

    def __init__(self, bus: FeetechBus) -> None:
        self.bus = bus

    @classmethod
    async def open(cls, path: str, **config: Any) -> BusClient:
        bus = FeetechBus(FeetechBusConfig(port=path, **config))
        await bus.open()
        return cls(bus)

    async def close(self) -> None:
        await self.bus.close()

    @contextlib.contextmanager
    def _mapped(self):  # type: ignore[no-untyped-def]
        from server.devices.errors import DeviceReportedError, DeviceTimeout, ProtocolError

        try:
            yield
        except DeviceTimeout as e:
            raise BusFailure("timeout", str(e)) from e
        except ProtocolError as e:
            raise BusFailure("corrupt", str(e)) from e
        except DeviceReportedError as e:
            raise BusFailure("servo_error", str(e)) from e
        except DeviceError:
            raise

    async def ping(self, servo_id: int) -> int:
        with self._mapped():
            await self.bus.ping(servo_id)
            return await self.bus.read(servo_id, "model")

    async def read(self, servo_id: int, address: int, size: int) -> int:
        with self._mapped():
            return int.from_bytes(await self.bus.read_bytes(servo_id, address, size), "little")

    async def write(self, servo_id: int, address: int, size: int, value: int) -> None:
        with self._mapped():
            await self.bus.write_bytes(servo_id, address, value.to_bytes(size, "little"))

    async def sync_read_positions(self, ids: list[int]) -> dict[int, int]:
        with self._mapped():
            return await self.bus.sync_read("present_position", ids)

    async def sync_write_goals(self, goals: dict[int, int]) -> None:
        with self._mapped():
            await self.bus.sync_write("goal_position", goals)
