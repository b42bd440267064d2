"""The Feetech bus emulator: framing, motion in device time, what it answers and when."""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator
from pathlib import Path

import pytest
from feetech_support import START, running_bus
from hypothesis import given, settings
from hypothesis import strategies as st

from server.devices.errors import DeviceTimeout
from server.devices.feetech.bus import FeetechBus
from server.devices.feetech.config import FeetechBusConfig
from server.devices.feetech.protocol import Instruction, encode_instruction
from server.sim.emulators.feetech import FeetechBusEmulator, split_packets
from server.sim.motion import Trapezoid

SLOW = 0.05  # time_scale of the timing tests: 20 times real time


@pytest.fixture
async def emu(tmp_path: Path) -> AsyncIterator[FeetechBusEmulator]:
    async with running_bus(tmp_path / "bus") as e:
        yield e


@pytest.fixture
async def slow_emu(tmp_path: Path) -> AsyncIterator[FeetechBusEmulator]:
    async with running_bus(tmp_path / "bus", time_scale=SLOW) as e:
        yield e


async def open_bus(emu: FeetechBusEmulator) -> FeetechBus:
    bus = FeetechBus(FeetechBusConfig(port=emu.path, timeout_s=0.1, retries=0))
    await bus.open()
    return bus


# -- framing ------------------------------------------------------------------------------

packets = st.builds(
    encode_instruction,
    st.integers(0, 0xFE),
    st.sampled_from(list(Instruction)),
    st.binary(max_size=20),
)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.binary(max_size=10).map(lambda b: b.replace(b"\xff", b"")), packets)))
def test_split_finds_every_packet_among_noise(stream: list[tuple[bytes, bytes]]) -> None:
    """Noise between packets (without FF, which could start a header) is skipped."""
    buf = bytearray(b"".join(noise + packet for noise, packet in stream))
    found, rejected = split_packets(buf)
    assert found == [packet for _, packet in stream]
    assert rejected == 0


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_split_against_garbage(junk: bytes) -> None:
    buf = bytearray(junk)
    found, _ = split_packets(buf)
    for frame in found:
        assert frame[:2] == b"\xff\xff" and len(frame) == frame[3] + 4
        assert frame[-1] == ~sum(frame[2:-1]) & 0xFF
    assert len(buf) <= len(junk)


async def test_a_wrong_checksum_is_dropped_unanswered(emu: FeetechBusEmulator) -> None:
    bus = await open_bus(emu)
    try:
        bad = bytearray(encode_instruction(1, Instruction.WRITE, bytes((41, 77))))
        bad[-1] ^= 1
        await bus.line.transact(bytes(bad), None)
        await bus.ping(1)  # the next good packet is understood
        assert emu.rejected == 1
        assert emu.servo(1).table[41] == 0  # and the bad one did nothing
    finally:
        await bus.close()


# -- motion -------------------------------------------------------------------------------


async def test_motion_follows_speed_and_acceleration(slow_emu: FeetechBusEmulator) -> None:
    bus = await open_bus(slow_emu)
    try:
        await bus.write(1, "acceleration", 50)  # 5000 steps/s^2
        await bus.write(1, "goal_speed", 2000)
        await bus.write(1, "torque_enable", 1)
        t0 = time.monotonic()
        await bus.write(1, "goal_position", START[1] + 1500)
        t1 = time.monotonic()
        plan = Trapezoid(START[1], START[1] + 1500, 2000.0, 5000.0, 0.0)
        assert plan.duration() == pytest.approx(1.15)  # 0.4 s ramps, 0.75 s cruise
        samples = 0
        while (await bus.read(1, "moving")) == 1:
            before = time.monotonic()
            p = await bus.read(1, "present_position")
            after = time.monotonic()
            # Wherever it is, it is where the plan puts it at some instant of the read.
            low = plan.position_at((before - t1) / SLOW)
            high = plan.position_at((after - t0) / SLOW)
            assert low - 1 <= p <= high + 1
            samples += 1
        assert samples >= 3
        assert time.monotonic() - t0 >= plan.duration() * SLOW * 0.9
        assert await bus.read(1, "present_position") == START[1] + 1500
        assert await bus.read(1, "present_speed") == 0
    finally:
        await bus.close()


async def test_speed_is_signed_and_torque_off_stops(slow_emu: FeetechBusEmulator) -> None:
    bus = await open_bus(slow_emu)
    try:
        await bus.write(2, "goal_speed", 1000)
        await bus.write(2, "torque_enable", 1)
        await bus.write(2, "goal_position", 200)  # downward, 1.0 device s
        await asyncio.sleep(0.3 * SLOW)
        assert await bus.read(2, "present_speed") == -1000
        await bus.write(2, "torque_enable", 0)
        stopped = await bus.read(2, "present_position")
        assert 200 < stopped < START[2]
        await asyncio.sleep(0.3 * SLOW)
        assert await bus.read(2, "present_position") == stopped
        assert await bus.read(2, "moving") == 0
    finally:
        await bus.close()


async def test_goals_are_held_within_the_angle_limits(emu: FeetechBusEmulator) -> None:
    bus = await open_bus(emu)
    try:
        await bus.write(3, "min_angle_limit", 500)
        await bus.write(3, "max_angle_limit", 3000)
        await bus.write(3, "torque_enable", 1)
        await bus.write(3, "goal_position", 4000)
        assert await bus.read(3, "present_position") == 3000
        await bus.write(3, "goal_position", 10)
        assert await bus.read(3, "present_position") == 500
    finally:
        await bus.close()


# -- what is answered ---------------------------------------------------------------------


async def test_status_level_zero_answers_only_reads(emu: FeetechBusEmulator) -> None:
    bus = await open_bus(emu)
    try:
        with pytest.raises(DeviceTimeout):  # in force at once: this write goes unanswered
            await bus.write(4, "status_level", 0)
        with pytest.raises(DeviceTimeout):
            await bus.write(4, "acceleration", 12)  # done, but not acknowledged
        assert await bus.read(4, "acceleration") == 12
        await bus.ping(4)
    finally:
        await bus.close()


async def test_a_servo_power_cut_loses_its_ram(emu: FeetechBusEmulator) -> None:
    bus = await open_bus(emu)
    try:
        await bus.write(5, "torque_enable", 1)
        emu.servo_faults[5].set("disconnect", count=1)
        with pytest.raises(DeviceTimeout):
            await bus.ping(5)
        assert await bus.read(5, "torque_enable") == 0
        assert await bus.read(5, "id") == 5  # EEPROM survives
    finally:
        await bus.close()


async def test_ids_are_configurable_and_checked() -> None:
    from server.sim.clock import SimClock

    assert list(FeetechBusEmulator(SimClock(0), [7, 8]).servos) == [7, 8]
    with pytest.raises(ValueError, match="servo id 254"):
        FeetechBusEmulator(SimClock(0), [254])
