"""The SO-101 driver against the Feetech bus emulator, over a real pty."""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncIterator
from pathlib import Path

import numpy as np
import pytest
from conftest import until
from so101_support import arm_on, bus_emulator, head_on, started

from server.devices.arm.so101 import kinematics as kin
from server.devices.arm.so101.driver import So101Arm
from server.devices.errors import LimitError, NotReady
from server.devices.events import DeviceState
from server.sim.emulators.feetech import FeetechBusEmulator

Rig = tuple[FeetechBusEmulator, So101Arm]


@pytest.fixture
async def rig(tmp_path: Path) -> AsyncIterator[Rig]:
    async with bus_emulator(tmp_path / "bus", time_scale=0.05) as emu:
        arm = arm_on(emu.path)
        await started(arm)
        try:
            yield emu, arm
        finally:
            await arm.close()


def xyz(arm: So101Arm) -> np.ndarray:
    p = arm.pose()
    return np.array([p["x_mm"], p["y_mm"], p["z_mm"]], float)


def goals(emu: FeetechBusEmulator, ids: range = range(1, 7)) -> list[int]:
    return [int.from_bytes(emu.servo(i).table[42:44], "little") for i in ids]


async def test_homing_pings_every_joint_and_holds_where_it_stands(rig: Rig) -> None:
    emu, arm = rig
    assert arm.state == DeviceState.READY and arm.homed
    assert all(emu.servo(i).torque for i in range(1, 7))
    assert not any(emu.servo(i).torque for i in range(7, 11))  # the heads' servos untouched
    assert goals(emu) == [2048] * 6  # torque on where it stood: no jump
    # Every count at its nominal zero is the URDF's zero pose: gripper level, straight ahead.
    np.testing.assert_allclose(
        xyz(arm), kin.fk(arm.config.geometry, kin.from_urdf(np.zeros(5)))[:3], atol=0.01
    )
    assert arm.gripper_yaw_rad() == pytest.approx(0.0)


async def test_move_to_reaches_the_target_through_the_nominal_model(rig: Rig) -> None:
    emu, arm = rig
    result = await arm.move_to(320.0, 60.0, 90.0)
    assert not result.interrupted and not result.clipped
    np.testing.assert_allclose(xyz(arm), [320.0, 60.0, 90.0], atol=0.6)  # 0.088° a count
    q, _ = kin.solve(arm.config.geometry, 320.0, 60.0, 90.0, 0.0, 0.0)
    assert q is not None
    assert goals(emu, range(1, 6)) == [int(v) for v in arm.encoders.to_raw(kin.to_urdf(q))]
    assert arm.gripper_yaw_rad() == pytest.approx(math.atan2(60.0, 320.0), abs=2e-3)
    assert not any(emu.servo(i).moving() for i in range(1, 7))


@pytest.mark.parametrize(
    ("target", "why"),
    [
        ((200.0, 0.0, 30.0), "wrist flex"),
        ((320.0, 0.0, -40.0), "table clearance"),
        ((-100.0, 300.0, 80.0), "heading"),
        ((320.0, float("nan"), 80.0), "non-finite"),
    ],
)
async def test_a_target_out_of_bounds_writes_nothing(
    rig: Rig, target: tuple[float, float, float], why: str
) -> None:
    emu, arm = rig
    before, sent = goals(emu), len(arm.servo_bus.line.tx_log)  # type: ignore[union-attr]
    with pytest.raises(LimitError, match=why):
        await arm.move_to(*target)
    assert goals(emu) == before
    assert len(arm.servo_bus.line.tx_log) == sent  # type: ignore[union-attr]
    assert arm.state == DeviceState.READY and arm.fault is None  # refused, not a fault


async def test_reachable_asks_what_a_move_would_and_writes_nothing(rig: Rig) -> None:
    emu, arm = rig
    before, sent = goals(emu), len(arm.servo_bus.line.tx_log)  # type: ignore[union-attr]
    assert arm.reachable(320.0, 60.0, 90.0) == (True, "ok")
    ok, why = arm.reachable(200.0, 0.0, 30.0)  # level, the wrist would bend beyond 95°
    assert not ok and "wrist flex" in why
    assert arm.reachable(200.0, 0.0, 30.0, pitch_deg=-40.0)[0]  # tilted down, it need not
    assert not arm.reachable(320.0, 0.0, -40.0)[0] and arm.floor_mm == -30.0
    assert goals(emu) == before
    assert len(arm.servo_bus.line.tx_log) == sent  # type: ignore[union-attr]


async def test_the_servos_own_angle_limits_are_read_and_kept(tmp_path: Path) -> None:
    async with bus_emulator(tmp_path / "bus") as emu:
        table = emu.servo(2).table
        table[11:13] = (2200).to_bytes(2, "little")  # the lift may not go beyond 2200 counts
        arm = arm_on(emu.path)
        await started(arm)
        try:
            low = arm.pose()
            with pytest.raises(LimitError, match=r"servo 2 \(shoulder lift\).*0\.\.2200"):
                await arm.move_to(300.0, 0.0, 40.0)  # needs the lift far forward
            assert arm.pose() == low
        finally:
            await arm.close()


async def test_relative_moves_are_resolved_in_turn(rig: Rig) -> None:
    _, arm = rig
    await arm.move_to(330.0, 0.0, 100.0)
    start = xyz(arm)
    await asyncio.gather(arm.move_by(10.0, 0.0, 0.0), arm.move_by(0.0, 15.0, -20.0))
    np.testing.assert_allclose(xyz(arm), start + np.array([10.0, 15.0, -20.0]), atol=1.0)


async def test_a_relative_move_out_of_the_workspace_is_refused_from_where_it_is(rig: Rig) -> None:
    emu, arm = rig
    await arm.move_to(330.0, 0.0, 40.0)
    before = goals(emu)
    with pytest.raises(LimitError, match="table clearance"):
        await arm.move_by(0.0, 0.0, -80.0)
    assert goals(emu) == before


async def test_a_halt_stops_the_arm_where_it_is_under_torque(tmp_path: Path) -> None:
    async with bus_emulator(tmp_path / "bus", time_scale=1.0) as emu:
        arm = arm_on(emu.path, speed_steps_s=300)  # about 26°/s: the move takes seconds
        await started(arm)
        try:
            move = asyncio.create_task(arm.move_to(300.0, 100.0, 60.0))
            await until(lambda: emu.servo(1).moving(), 5.0)
            await asyncio.sleep(0.3)
            await arm.halt()
            result = await move
            assert result.interrupted
            await asyncio.sleep(0.3)
            assert not any(emu.servo(i).moving() for i in range(1, 7))
            assert all(emu.servo(i).torque for i in range(1, 7))  # holds, does not drop
            assert abs(xyz(arm)[1] - 100.0) > 20.0  # stopped well short
        finally:
            await arm.close()


async def test_an_interlock_refuses_at_the_write(rig: Rig) -> None:
    emu, arm = rig
    before = goals(emu)
    arm.interlock = lambda: "e-stop"
    with pytest.raises(NotReady, match="e-stop"):
        await arm.move_to(320.0, 0.0, 80.0)
    assert goals(emu) == before


async def test_the_jaw_moves_the_gripper_servo_and_the_stripes_frame_stays(rig: Rig) -> None:
    _, arm = rig
    result = await arm.set_jaw(30.0)
    assert not result.clipped
    assert arm.position()["opening_mm"] == pytest.approx(30.0, abs=0.2)
    assert arm.jaw_mm == arm.config.fiducial_frame_mm  # what G_w is measured against
    assert arm.jaw_range_mm == (0.0, arm.config.geometry.jaw_max_mm)
    wide = await arm.set_jaw(500.0)
    assert wide.clipped == ["jaw_mm"] and wide.sent == {"jaw_mm": arm.config.geometry.jaw_max_mm}
    await arm.close_jaw()
    assert arm.position()["opening_mm"] == pytest.approx(0.0, abs=0.2)
    with pytest.raises(LimitError):
        await arm.set_jaw(float("inf"))


async def test_a_servo_that_stops_answering_latches_a_fault(rig: Rig) -> None:
    emu, arm = rig
    emu.servo_faults[3].set("no_answer")
    with pytest.raises(Exception, match="servo"):
        await arm.move_to(320.0, 0.0, 80.0)
    await until(lambda: arm.state == DeviceState.FAULTED)
    assert "3" in (arm.fault or "")
    emu.servo_faults[3].clear()
    await arm.reset()
    await until(lambda: arm.state == DeviceState.READY, 10.0)
    await arm.move_to(320.0, 0.0, 80.0)


async def test_a_corrupt_reply_latches_a_fault(rig: Rig) -> None:
    emu, arm = rig
    emu.faults.set("bad_checksum")
    await until(lambda: arm.state == DeviceState.FAULTED)
    assert "checksum" in (arm.fault or "")
    emu.faults.clear()


async def test_arm_and_both_heads_share_one_bus_without_interleaving(tmp_path: Path) -> None:
    async with bus_emulator(tmp_path / "bus", time_scale=0.05) as emu:
        arm, left, right = arm_on(emu.path), head_on(emu.path, "left"), head_on(emu.path, "right")
        await started(arm, left, right)
        try:
            assert arm.servo_bus is left.servo_bus is right.servo_bus
            for _ in range(3):
                await asyncio.gather(
                    arm.move_by(0.0, 10.0, -10.0),
                    left.move_by(math.radians(5), math.radians(-3)),
                    right.move_by(math.radians(-4), math.radians(2)),
                )
            assert emu.rejected == 0
            assert all(d.fault is None for d in (arm, left, right))
            pan_l, _ = left.angles()
            pan_r, _ = right.angles()
            assert pan_l == pytest.approx(math.radians(15), abs=0.01)
            assert pan_r == pytest.approx(math.radians(-12), abs=0.01)
        finally:
            for d in (arm, left, right):
                await d.close()
