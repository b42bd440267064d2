"""Our Feetech bus against the emulator: errors, retries, the motion gate, a shared bus."""

from __future__ import annotations

import asyncio
import random
from collections.abc import AsyncIterator
from pathlib import Path

import pytest
from conftest import until
from feetech_support import IDS, START, running_bus

from server.devices.errors import (
    DeviceDisconnected,
    DeviceReportedError,
    DeviceTimeout,
    MotionDropped,
    ProtocolError,
)
from server.devices.feetech.bus import FeetechBus, ServoError
from server.devices.feetech.config import FeetechBusConfig
from server.devices.feetech.protocol import BROADCAST_ID
from server.sim.emulators.feetech import FeetechBusEmulator


@pytest.fixture
async def emu(tmp_path: Path) -> AsyncIterator[FeetechBusEmulator]:
    async with running_bus(tmp_path / "bus") as e:
        yield e


@pytest.fixture
async def bus(emu: FeetechBusEmulator) -> AsyncIterator[FeetechBus]:
    b = FeetechBus(FeetechBusConfig(port=emu.path, timeout_s=0.1, retries=2))
    await b.open()
    yield b
    await b.close()


async def settle(emu: FeetechBusEmulator, seen: int) -> None:
    """Wait until the emulator has taken a packet beyond ``seen`` (writes with no reply)."""
    await until(lambda: emu.packets_seen > seen, 1.0, "the emulator took the packet")


def test_config_refuses_nonsense() -> None:
    with pytest.raises(ValueError, match="retries"):
        FeetechBusConfig(port="/dev/null", retries=-1)
    with pytest.raises(ValueError, match="timeout_s"):
        FeetechBusConfig(port="/dev/null", timeout_s=0)
    assert FeetechBusConfig(port="x").baudrate == 1_000_000


async def test_typed_reads_and_writes(bus: FeetechBus, emu: FeetechBusEmulator) -> None:
    assert await bus.read(1, "model") == 777
    assert await bus.read(7, "present_position") == START[7]
    await bus.write(7, "goal_speed", -300)  # sign-magnitude, bit 15
    assert emu.servo(7).table[46:48] == bytes((300 & 0xFF, 0x80 | 300 >> 8))
    assert await bus.read(7, "goal_speed") == -300
    with pytest.raises(ValueError, match="read-only"):
        await bus.write(7, "present_position", 5)
    with pytest.raises(ValueError, match="servo id 254"):
        await bus.read(BROADCAST_ID, "id")


async def test_reads_are_retried(bus: FeetechBus, emu: FeetechBusEmulator) -> None:
    emu.servo_faults[2].set("no_answer", count=2)
    seen = emu.packets_seen
    assert await bus.read(2, "present_position") == START[2]
    assert emu.packets_seen == seen + 3  # two lost, the third answered


async def test_a_servo_that_stays_silent_times_out_naming_it(
    bus: FeetechBus, emu: FeetechBusEmulator
) -> None:
    emu.servo_faults[2].set("no_answer")
    seen = emu.packets_seen
    with pytest.raises(DeviceTimeout, match=r"read servo 2 .*\(3 attempts\)"):
        await bus.read(2, "present_position")
    assert emu.packets_seen == seen + 3


async def test_writes_are_never_resent(bus: FeetechBus, emu: FeetechBusEmulator) -> None:
    await bus.write(3, "torque_enable", 1)
    # The servo takes the goal but its reply is lost: a re-send could only move it again.
    emu.servo_faults[3].set("bad_checksum", count=1)
    seen = emu.packets_seen
    with pytest.raises(ProtocolError, match="wrong checksum from servo 3"):
        await bus.write(3, "goal_position", 3500)
    assert emu.packets_seen == seen + 1
    assert round(emu.servo(3).position()) == 3500
    emu.servo_faults[3].set("no_answer", count=1)
    with pytest.raises(DeviceTimeout, match=r"write servo 3 .*\(1 attempt\)"):
        await bus.write(3, "goal_position", 100)
    assert emu.packets_seen == seen + 2


async def test_error_bits_raise_a_device_reported_error(
    bus: FeetechBus, emu: FeetechBusEmulator
) -> None:
    emu.servo_faults[8].set("error", count=1)  # overload, command not executed
    with pytest.raises(ServoError, match="servo 8 reports overload") as e:
        await bus.write(8, "acceleration", 9)
    assert isinstance(e.value, DeviceReportedError) and e.value.error == 0x20
    assert await bus.read(8, "acceleration") == 0


async def test_garbage_is_a_protocol_error(bus: FeetechBus, emu: FeetechBusEmulator) -> None:
    emu.faults.set("garbage")
    with pytest.raises(ProtocolError, match="does not start with FF FF"):
        await bus.ping(1)
    emu.faults.clear()
    await bus.ping(1)  # the line was flushed: no stale bytes taken for the reply


async def test_sync_read_names_the_silent_servo(bus: FeetechBus, emu: FeetechBusEmulator) -> None:
    emu.servo_faults[5].set("no_answer")
    with pytest.raises(DeviceTimeout, match=r"no answer from servo\(s\) \[5\]"):
        await bus.sync_read("present_position", IDS)
    emu.servo_faults[5].clear()
    emu.servo_faults[9].set("wrong_id", count=1)  # answers as servo 10, twice over
    assert await bus.sync_read("present_position", IDS) == START  # retried
    with pytest.raises(ValueError, match="distinct"):
        await bus.sync_read("present_position", [1, 1])


async def test_a_pulled_cable_is_a_disconnect(bus: FeetechBus, emu: FeetechBusEmulator) -> None:
    emu.faults.set("disconnect")
    with pytest.raises((DeviceDisconnected, DeviceTimeout)):
        await bus.ping(1)
    with pytest.raises(DeviceDisconnected):
        for _ in range(5):  # the hang-up is seen at the latest on the next request
            await bus.ping(1)
            await asyncio.sleep(0.02)
    emu.faults.clear()
    await bus.close()
    await asyncio.sleep(0.1)
    await bus.open()  # the emulator is back on a fresh pty at the same path
    await bus.ping(1)


async def test_the_gate_is_checked_under_the_lock(bus: FeetechBus, emu: FeetechBusEmulator):
    """A motion write waiting behind a slow read is checked when it gets the bus, not when
    it was given: a halt in between drops it."""
    await bus.write(4, "torque_enable", 1)
    halted = False

    def gate() -> None:
        if halted:
            raise MotionDropped("servo 4: halted after the command was given")

    emu.servo_faults[1].set("delay", count=1, delay_s=0.05)
    slow = asyncio.create_task(bus.read(1, "present_position"))
    await asyncio.sleep(0.01)  # the read holds the bus
    move = asyncio.create_task(bus.write(4, "goal_position", 3900, gate=gate))
    await asyncio.sleep(0.01)
    halted = True  # the halt lands while the write waits for the bus
    seen = emu.packets_seen
    assert await slow == START[1]
    with pytest.raises(MotionDropped):
        await move
    await asyncio.sleep(0.05)
    assert emu.packets_seen == seen  # nothing written
    assert round(emu.servo(4).position()) == START[4]
    for write in (
        bus.sync_write("goal_position", {4: 3900}, gate=gate),
        bus.action(gate=gate),
        bus.reg_write(4, "goal_position", 3900, gate=gate),
    ):
        with pytest.raises(MotionDropped):
            await write
    assert emu.packets_seen == seen


async def test_a_shared_bus_never_interleaves(bus: FeetechBus, emu: FeetechBusEmulator):
    """Many devices' requests at once, replies held back at random: each gets its own."""
    rng = random.Random(7)
    for servo_id in IDS:
        emu.servo_faults[servo_id].set("delay", count=3, delay_s=rng.uniform(0.0, 0.01))

    async def one(servo_id: int) -> None:
        assert await bus.read(servo_id, "id") == servo_id
        assert await bus.read(servo_id, "present_position") == START[servo_id]

    async def everyone() -> None:
        assert await bus.sync_read("present_position", IDS) == START

    await asyncio.gather(*(one(i) for i in IDS), everyone(), everyone())


async def test_reg_write_and_action(bus: FeetechBus, emu: FeetechBusEmulator) -> None:
    for servo_id in (1, 2):
        await bus.write(servo_id, "torque_enable", 1)
        await bus.reg_write(servo_id, "goal_position", 3000 + servo_id)
    assert round(emu.servo(1).position()) == START[1]  # staged, not moving yet
    seen = emu.packets_seen
    await bus.action()
    await settle(emu, seen)
    assert await bus.sync_read("present_position", [1, 2]) == {1: 3001, 2: 3002}


async def test_broadcast_write_reaches_every_servo(bus: FeetechBus, emu: FeetechBusEmulator):
    seen = emu.packets_seen
    await bus.write(BROADCAST_ID, "acceleration", 33)
    await settle(emu, seen)
    assert all(emu.servo(i).table[41] == 33 for i in IDS)
