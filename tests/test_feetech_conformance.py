"""Conformance: the vendor's SDK and our driver, each against the bus emulator on a real pty.

Every test runs twice, once with ``scservo_sdk`` (ftservo-python-sdk, the vendor's own
code) as the client and once with ``FeetechBus``: what the SDK accepts from the emulator our
driver must accept too, and the faults that the SDK sees as a timeout or a corrupt packet
our driver raises as its own errors.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from pathlib import Path

import pytest
import scservo_sdk as scs
from conftest import until
from feetech_support import IDS, START, BusClient, BusFailure, SdkClient, running_bus

from server.sim.emulators.feetech import FeetechBusEmulator

Client = SdkClient | BusClient


@pytest.fixture
async def emu(tmp_path: Path) -> AsyncIterator[FeetechBusEmulator]:
    async with running_bus(tmp_path / "bus") as e:
        yield e


@pytest.fixture(params=["sdk", "ours"])
async def client(request: pytest.FixtureRequest, emu: FeetechBusEmulator) -> AsyncIterator[Client]:
    c: Client
    if request.param == "sdk":
        c = SdkClient(emu.path)
    else:
        c = await BusClient.open(emu.path, retries=0)
    yield c
    await c.close()


async def test_ping_every_id(client: Client) -> None:
    for servo_id in IDS:
        assert await client.ping(servo_id) == 777  # the STS3215's model number


async def test_an_absent_id_times_out(client: Client) -> None:
    with pytest.raises(BusFailure) as e:
        await client.ping(11)
    assert e.value.kind == "timeout"


async def test_read_single_registers(client: Client) -> None:
    assert await client.read(4, scs.SMS_STS_ID, 1) == 4
    assert await client.read(4, scs.SMS_STS_PRESENT_POSITION_L, 2) == START[4]
    assert await client.read(4, scs.SMS_STS_PRESENT_VOLTAGE, 1) == 120
    assert await client.read(4, scs.SMS_STS_MAX_ANGLE_LIMIT_L, 2) == 4095


async def test_write_single_registers(client: Client, emu: FeetechBusEmulator) -> None:
    await client.write(2, scs.SMS_STS_ACC, 1, 50)
    assert await client.read(2, scs.SMS_STS_ACC, 1) == 50
    await client.write(2, scs.SMS_STS_GOAL_POSITION_L, 2, 3000)
    assert await client.read(2, scs.SMS_STS_PRESENT_POSITION_L, 2) == START[2]  # torque off
    await client.write(2, scs.SMS_STS_TORQUE_ENABLE, 1, 1)
    # Device time runs at time_scale 0: the move is over as soon as it starts.
    assert await client.read(2, scs.SMS_STS_PRESENT_POSITION_L, 2) == 3000
    assert emu.servo(2).table[scs.SMS_STS_GOAL_POSITION_L] == 3000 & 0xFF
    assert round(emu.servo(3).position()) == START[3]  # nobody else moved


async def test_sync_read_present_positions(client: Client) -> None:
    assert await client.sync_read_positions(IDS) == START


async def test_sync_write_then_sync_read(client: Client, emu: FeetechBusEmulator) -> None:
    for servo_id in IDS:
        await client.write(servo_id, scs.SMS_STS_TORQUE_ENABLE, 1, 1)
    seen = emu.packets_seen
    goals = {i: 2048 + 37 * i for i in IDS}
    await client.sync_write_goals(goals)  # returns at once: nothing answers a sync write
    await until(lambda: emu.packets_seen > seen, 1.0, "the emulator took the sync write")
    assert emu.packets_seen == seen + 1  # one broadcast packet for all ten
    assert await client.sync_read_positions(IDS) == goals


async def test_error_bits_are_reported(client: Client, emu: FeetechBusEmulator) -> None:
    emu.servo(5).alarm = 0x04  # overheat
    with pytest.raises(BusFailure, match=r"(?i)overheat") as e:
        await client.read(5, scs.SMS_STS_PRESENT_TEMPERATURE, 1)
    assert e.value.kind == "servo_error"


@pytest.mark.parametrize("mode", ["garbage", "bad_checksum"])
async def test_a_corrupt_reply_is_refused(client: Client, emu: FeetechBusEmulator, mode: str):
    emu.servo_faults[3].set(mode, count=1)
    with pytest.raises(BusFailure) as e:
        await client.read(3, scs.SMS_STS_PRESENT_POSITION_L, 2)
    # The SDK skips bytes until a header and times out if it never finds a packet.
    assert e.value.kind in (("corrupt", "timeout") if client.name == "sdk" else ("corrupt",))
    assert await client.read(3, scs.SMS_STS_PRESENT_POSITION_L, 2) == START[3]


async def test_a_reply_from_the_wrong_servo_is_refused(client: Client, emu: FeetechBusEmulator):
    emu.servo_faults[3].set("wrong_id", count=1)
    with pytest.raises(BusFailure) as e:
        await client.read(3, scs.SMS_STS_PRESENT_POSITION_L, 2)
    # The SDK waits on for servo 3 and times out; ours says whose reply it was.
    if client.name == "ours":
        assert e.value.kind == "corrupt"
        assert "reply from servo 4 to a request to servo 3" in str(e.value)
    else:
        assert e.value.kind == "timeout"


async def test_a_servo_that_stops_answering(client: Client, emu: FeetechBusEmulator) -> None:
    assert await client.ping(6) == 777
    emu.servo_faults[6].set("no_answer")
    with pytest.raises(BusFailure) as e:
        await client.ping(6)
    assert e.value.kind == "timeout"
    with pytest.raises(BusFailure):
        await client.sync_read_positions(IDS)
    emu.servo_faults[6].clear()
    assert await client.sync_read_positions(IDS) == START
