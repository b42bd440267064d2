"""The STS pan-tilt head against the Feetech bus emulator, over a real pty."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import pytest
from conftest import until
from so101_support import bus_emulator, head_on, started

from server.devices.errors import LimitError
from server.devices.events import DeviceState

STEP = 2 * math.pi / 4096


def goal(emu, i: int) -> int:  # type: ignore[no-untyped-def]
    return int.from_bytes(emu.servo(i).table[42:44], "little")


async def test_connect_learns_limits_and_reads_angles(tmp_path: Path) -> None:
    start = {7: 2048 + 100, 8: 2048 - 50}
    async with bus_emulator(tmp_path / "bus", positions=start) as emu:
        emu.servo(8).table[9:11] = (1900).to_bytes(2, "little")  # tilt: a servo limit
        head = head_on(emu.path)
        await started(head)
        try:
            assert head.state == DeviceState.READY
            pan, tilt = head.angles()
            assert pan == pytest.approx(100 * STEP) and tilt == pytest.approx(-50 * STEP)
            limits = head.limits_rad()
            assert limits["pan"] == pytest.approx((math.radians(-90), math.radians(90)), abs=STEP)
            assert limits["tilt"][0] == pytest.approx(-148 * STEP)  # narrowed by the servo
            assert emu.servo(7).torque and emu.servo(8).torque
            assert goal(emu, 7) == start[7]  # torque on where it stood
        finally:
            await head.close()


async def test_moves_clip_to_the_limits_and_say_so(tmp_path: Path) -> None:
    async with bus_emulator(tmp_path / "bus", time_scale=0.05) as emu:
        head = head_on(emu.path)
        await started(head)
        try:
            r = await head.move_to(math.radians(20), math.radians(-10))
            assert not r.clipped and not r.interrupted
            assert head.angles() == pytest.approx((math.radians(20), math.radians(-10)), abs=STEP)
            r = await head.move_to(math.radians(120), math.radians(-10))
            assert r.clipped == ["pan_rad"]
            assert head.angles()[0] == pytest.approx(math.radians(90), abs=STEP)
            r = await head.move_by(math.radians(-30), math.radians(5))
            assert head.angles() == pytest.approx(
                (math.radians(60), math.radians(-5)), abs=2 * STEP
            )
        finally:
            await head.close()


async def test_a_non_finite_target_sends_nothing(tmp_path: Path) -> None:
    async with bus_emulator(tmp_path / "bus") as emu:
        head = head_on(emu.path)
        await started(head)
        try:
            sent = len(head.servo_bus.line.tx_log)  # type: ignore[union-attr]
            with pytest.raises(LimitError):
                await head.move_to(math.nan, 0.0)
            assert len(head.servo_bus.line.tx_log) == sent  # type: ignore[union-attr]
            assert head.fault is None
        finally:
            await head.close()


async def test_direction_and_zero_map_counts_to_angles(tmp_path: Path) -> None:
    async with bus_emulator(tmp_path / "bus") as emu:
        head = head_on(emu.path, "right", zero_raw=(1000, 3000), direction=(-1, 1))
        await started(head)
        try:
            await head.move_to(math.radians(10), math.radians(5))
            assert goal(emu, 9) == 1000 - round(math.radians(10) / STEP)
            assert goal(emu, 10) == 3000 + round(math.radians(5) / STEP)
        finally:
            await head.close()


async def test_a_halt_cuts_a_move_short(tmp_path: Path) -> None:
    async with bus_emulator(tmp_path / "bus", time_scale=1.0) as emu:
        head = head_on(emu.path, speed_deg_s=20.0)
        await started(head)
        try:
            move = asyncio.create_task(head.move_to(math.radians(80), 0.0))
            await until(lambda: emu.servo(7).moving(), 5.0)
            await asyncio.sleep(0.3)
            await head.halt()
            result = await move
            assert result.interrupted
            await asyncio.sleep(0.2)
            assert not emu.servo(7).moving()
            assert head.angles()[0] < math.radians(40)
        finally:
            await head.close()


async def test_a_silent_servo_latches_the_head_not_the_other(tmp_path: Path) -> None:
    async with bus_emulator(tmp_path / "bus", time_scale=0.05) as emu:
        left, right = head_on(emu.path, "left"), head_on(emu.path, "right")
        await started(left, right)
        try:
            emu.servo_faults[8].set("no_answer")
            await until(lambda: left.state == DeviceState.FAULTED)
            assert "8" in (left.fault or "")
            await right.move_to(math.radians(10), 0.0)  # the bus still serves the other head
            assert right.fault is None
            emu.servo_faults[8].clear()
            await left.reset()
            await until(lambda: left.state == DeviceState.READY, 10.0)
        finally:
            await left.close()
            await right.close()
