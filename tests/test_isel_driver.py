"""The ISEL stand driver against its emulator, over a real pty."""

from __future__ import annotations

import asyncio
import math
import re
from collections.abc import AsyncIterator, Awaitable, Callable
from pathlib import Path
from typing import Any

import pytest
import pytest_asyncio
from conftest import until as wait_for

from server.devices.errors import DeviceError, LimitError, NotReady
from server.devices.events import DeviceState, EventBus, StateEvent
from server.devices.serial_line import SerialConfig
from server.devices.stand.isel.config import StandConfig
from server.devices.stand.isel.driver import IselStand
from server.sim.clock import SimClock
from server.sim.emulators.isel import IselEmulator

Rig = tuple[IselEmulator, IselStand]
MakeRig = Callable[..., Awaitable[Rig]]


@pytest_asyncio.fixture
async def make(tmp_path: Path) -> AsyncIterator[MakeRig]:
    made: list[Rig] = []

    async def _make(
        time_scale: float = 0.0,
        start_mm: tuple[float, float, float] = (100.0, 100.0, 300.0),
        bus: EventBus | None = None,
        **config: Any,
    ) -> Rig:
        emu = IselEmulator(SimClock(time_scale), start_mm=start_mm)
        path = await emu.start(tmp_path / f"stand{len(made)}")
        settings: dict[str, Any] = {
            "timeout_s": 0.3,
            "move_timeout_s": 1.0,
            "poll_interval_s": 0.05,
        }
        settings.update(config)
        stand = IselStand("stand", StandConfig(serial=SerialConfig(port=path), **settings), bus)
        made.append((emu, stand))
        await stand.start()
        await wait_for(lambda: stand.state in (DeviceState.READY, DeviceState.FAULTED))
        return emu, stand

    yield _make
    for emu, stand in made:
        await stand.close()
        await emu.close()


def sent_moves(stand: IselStand) -> list[bytes]:
    return [c for c in stand.line.tx_log if c[:3] in (b"@0M", b"@0A")]


async def test_connect_initialises_and_references(make: MakeRig) -> None:
    bus = EventBus()
    events: list[StateEvent] = []
    bus.subscribe(events.append)
    emu, stand = await make(bus=bus)
    assert stand.state == DeviceState.READY
    assert stand.homed
    assert emu.received[:3] == [b"@07\r", b"@0d2000,2000,2000\r", b"@0R7\r"]
    assert emu.referenced == (True, True, True)
    assert emu.axes_mm() == (0.0, 0.0, 0.0)
    assert stand.position() == {"left_mm": 0.0, "right_mm": 0.0, "height_mm": 0.0}
    states = [e.state for e in events]
    assert states[:3] == [DeviceState.CONNECTING, DeviceState.HOMING, DeviceState.READY]
    snap = stand.snapshot()
    assert snap["kind"] == "stand"
    assert snap["info"]["travel_mm"] == {"left_mm": 315.0, "right_mm": 315.0, "height_mm": 800.0}


async def test_moves_in_mm(make: MakeRig) -> None:
    emu, stand = await make()
    result = await stand.move_to(left_mm=120.5, height_mm=400.0)
    assert result.requested == {"left_mm": 120.5, "height_mm": 400.0}
    assert result.sent == result.requested
    assert not result.was_clipped
    assert emu.axes_mm() == (120.5, 0.0, 400.0)
    assert stand.position() == {"left_mm": 120.5, "right_mm": 0.0, "height_mm": 400.0}
    result = await stand.move_by(right_mm=50.0, height_mm=-100.25)
    assert result.sent == {"right_mm": 50.0, "height_mm": -100.25}
    assert emu.axes_mm() == (120.5, 50.0, 299.75)
    assert stand.position() == {"left_mm": 120.5, "right_mm": 50.0, "height_mm": 299.75}
    # Bytes on the wire: steps at 100 per mm, 40 mm/s = 4000 steps/s on every axis.
    assert sent_moves(stand) == [
        b"@0M12050,4000,0,4000,40000,4000\r",
        b"@0A0,4000,5000,4000,-10025,4000\r",
    ]
    assert stand.state == DeviceState.READY


async def test_targets_outside_travel_are_clipped(make: MakeRig) -> None:
    emu, stand = await make()
    result = await stand.move_to(left_mm=400.0, right_mm=-5.0, height_mm=100.0)
    assert result.sent == {"left_mm": 315.0, "right_mm": 0.0, "height_mm": 100.0}
    assert result.clipped == ["left_mm", "right_mm"]
    assert emu.axes_mm() == (315.0, 0.0, 100.0)
    result = await stand.move_by(height_mm=1000.0)
    assert result.requested == {"height_mm": 1000.0}
    assert result.sent == {"height_mm": 700.0}
    assert result.clipped == ["height_mm"]
    assert emu.axes_mm() == (315.0, 0.0, 800.0)
    assert stand.state == DeviceState.READY and stand.fault is None


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
async def test_non_finite_targets_raise_before_sending(make: MakeRig, bad: float) -> None:
    emu, stand = await make()
    with pytest.raises(LimitError):
        await stand.move_to(left_mm=10.0, height_mm=bad)
    with pytest.raises(LimitError):
        await stand.move_by(right_mm=bad)
    assert sent_moves(stand) == []
    assert stand.fault is None and stand.state == DeviceState.READY
    assert emu.axes_mm() == (0.0, 0.0, 0.0)


async def test_motion_refused_until_homed(tmp_path: Path) -> None:
    # A controller that does not answer is never initialised, so the stand never homes.
    emu = IselEmulator(SimClock(0))
    emu.faults.set("no_answer")
    path = await emu.start(tmp_path / "stand")
    stand = IselStand("stand", StandConfig(serial=SerialConfig(port=path), timeout_s=0.2))
    try:
        with pytest.raises(NotReady):
            await stand.move_to(left_mm=10.0)  # not even connected yet
        await stand.start()
        await wait_for(lambda: stand.state == DeviceState.FAULTED)
        assert not stand.homed
        with pytest.raises(NotReady):
            await stand.move_to(left_mm=10.0)
        assert emu.axes_mm() == (100.0, 100.0, 300.0)
        assert emu.received == []
    finally:
        await stand.close()
        await emu.close()


async def test_halt_mid_move(make: MakeRig) -> None:
    emu, stand = await make(time_scale=0.05, start_mm=(0.0, 0.0, 0.0))
    # 300 mm at 40 mm/s: 7.6 s of device time, 0.38 s wall.
    move = asyncio.create_task(stand.move_to(left_mm=300.0))
    await asyncio.sleep(0.12)
    await stand.halt()
    result = await asyncio.wait_for(move, 0.5)  # returns: a halt is not a fault
    assert result.sent == {"left_mm": 300.0}
    assert stand.fault is None
    assert stand.state == DeviceState.READY
    left = stand.position()["left_mm"]
    assert left is not None and 20.0 < left < 280.0
    assert left == pytest.approx(emu.axes_mm()[0], abs=0.01)
    await stand.move_to(left_mm=10.0)  # and it moves again
    assert emu.axes_mm()[0] == 10.0


async def test_device_error_code_latches_with_its_meaning(make: MakeRig) -> None:
    # 150 mm/s = 15000 steps/s, above what the controller accepts: it replies D.
    emu, stand = await make(speed_mm_s=150.0)
    with pytest.raises(DeviceError, match="speed out of range"):
        await stand.move_to(left_mm=10.0)
    assert stand.state == DeviceState.FAULTED
    assert emu.axes_mm() == (0.0, 0.0, 0.0)
    with pytest.raises(NotReady):
        await stand.move_to(left_mm=10.0)


@pytest.mark.parametrize(
    ("mode", "count", "pattern"),
    [
        ("no_answer", None, r"no reply"),
        ("garbage", None, r"unexpected"),
        ("error", None, r"'9' \(system error\)"),
        ("delay", 1, r"no reply"),
        ("disconnect", None, r"failed|not connected|closed|cannot open"),
        ("disconnect", 1, r"failed|not connected|closed|cannot open"),
    ],
)
async def test_fault_latches_reconnects_and_recovers_after_reset(
    make: MakeRig, mode: str, count: int | None, pattern: str
) -> None:
    emu, stand = await make()
    await stand.move_to(left_mm=10.0)
    references = emu.received.count(b"@0R7\r")
    # Longer than move_timeout_s: the reply comes too late.
    emu.faults.set(mode, count=count, delay_s=1.1)
    with pytest.raises(DeviceError):  # the move's own error, or NotReady if a poll was first
        await stand.move_to(left_mm=20.0)
    await wait_for(lambda: stand.state == DeviceState.FAULTED)
    assert stand.fault is not None and re.search(pattern, stand.fault), stand.fault
    if count is None:
        await asyncio.sleep(0.6)
        assert stand.state == DeviceState.FAULTED  # as long as the cause lasts
        emu.faults.clear()
    cleared_at = len(emu.received)
    # Reconnects (a fresh @07) once the cause has gone, but stays latched.
    await wait_for(lambda: stand.connected and b"@07\r" in emu.received[cleared_at:])
    assert stand.state == DeviceState.FAULTED
    with pytest.raises(NotReady):
        await stand.move_to(left_mm=30.0)
    await stand.reset()
    await wait_for(lambda: stand.state == DeviceState.READY)
    # The link was lost, so the stand was referenced again before it may move.
    assert emu.received.count(b"@0R7\r") == references + 1
    assert emu.referenced == (True, True, True)
    await stand.move_to(left_mm=30.0)
    assert emu.axes_mm()[0] == 30.0
    assert stand.fault is None and stand.state == DeviceState.READY
