"""The Movemaster arm driver against its emulator, over a real pty."""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator, Awaitable, Callable
from pathlib import Path

import numpy as np
import pytest
import pytest_asyncio
from conftest import until as wait_for

from server.devices.arm.movemaster.config import ArmConfig
from server.devices.arm.movemaster.driver import MovemasterArm
from server.devices.errors import (
    DeviceError,
    DeviceReportedError,
    LimitError,
    NotReady,
    ProtocolError,
)
from server.devices.events import DeviceState, EventBus, StateEvent
from server.devices.serial_line import SerialConfig
from server.sim.arm import GripperPose
from server.sim.clock import SimClock
from server.sim.emulators.movemaster import MovemasterEmulator

pytestmark = pytest.mark.slow  # `make test-fast` leaves this file out

Rig = tuple[MovemasterEmulator, MovemasterArm]
MakeRig = Callable[..., Awaitable[Rig]]


@pytest_asyncio.fixture
async def make(tmp_path: Path) -> AsyncIterator[MakeRig]:
    made: list[Rig] = []

    async def _make(
        time_scale: float = 0.01, bus: EventBus | None = None, seed: int = 0, **config: float
    ) -> Rig:
        emu = MovemasterEmulator(SimClock(time_scale), seed)
        path = await emu.start(tmp_path / f"arm{len(made)}")
        settings: dict[str, float] = {
            "timeout_s": 0.3,
            "move_timeout_s": 1.0,
            "poll_interval_s": 0.05,
        }
        settings.update(config)
        arm = MovemasterArm("arm", ArmConfig(serial=SerialConfig(port=path), **settings), bus)  # type: ignore[arg-type]
        made.append((emu, arm))
        await arm.start()
        await wait_for(lambda: arm.state in (DeviceState.READY, DeviceState.FAULTED))
        return emu, arm

    yield _make
    for emu, arm in made:
        await arm.close()
        await emu.close()


def sent(arm: MovemasterArm, *prefixes: bytes) -> list[bytes]:
    return [c for c in arm.line.tx_log if c.startswith(prefixes)]


def xyz(arm: MovemasterArm) -> np.ndarray:
    p = arm.pose()
    return np.array([p["x_mm"], p["y_mm"], p["z_mm"]], dtype=float)


async def test_connect_homes_with_nt_and_sets_the_speed(make: MakeRig) -> None:
    bus = EventBus()
    events: list[StateEvent] = []
    bus.subscribe(events.append)
    emu, arm = await make(bus=bus, speed=7)
    assert arm.state == DeviceState.READY and arm.homed
    assert emu.homed and emu.speed_level == 7
    assert arm.line.tx_log[:6] == [b"ER\r", b"NT\r", b"ER\r", b"SP 7\r", b"ER\r", b"WH\r"]
    assert [e.state for e in events][:3] == [
        DeviceState.CONNECTING,
        DeviceState.HOMING,
        DeviceState.READY,
    ]
    np.testing.assert_allclose(xyz(arm), [250, 0, 200], atol=2.5)
    assert set(arm.position()) == {"x_mm", "y_mm", "z_mm", "pitch_deg", "roll_deg", "jaw_mm"}
    assert arm.position()["jaw_mm"] is None  # nothing commanded yet
    assert arm.snapshot()["kind"] == "arm"


async def test_cartesian_moves(make: MakeRig) -> None:
    emu, arm = await make()
    result = await arm.move_to(300.04, 50.0, 100.0)
    assert result.sent == {
        "x_mm": 300.0,
        "y_mm": 50.0,
        "z_mm": 100.0,
        "pitch_deg": 0.0,
        "roll_deg": 0.0,
    }
    assert not result.was_clipped
    assert sent(arm, b"MP") == [b"MP 300.0,50.0,100.0,0.0,0.0\r"]
    np.testing.assert_allclose(xyz(arm), [300, 50, 100], atol=2.5)
    # The pose comes from WH: the arm's report, not the truth (which differs slightly).
    assert np.linalg.norm(emu.gripper_pose().position - xyz(arm)) < 8.0
    before = xyz(arm)
    result = await arm.move_by(10.0, -5.0, -20.0)
    assert result.sent == {"dx_mm": 10.0, "dy_mm": -5.0, "dz_mm": -20.0}
    assert sent(arm, b"DW") == [b"DW 10.0,-5.0,-20.0\r"]
    np.testing.assert_allclose(xyz(arm), before + np.array([10, -5, -20]), atol=2.5)
    await arm.move_to(320.0, -40.0, 80.0, pitch_deg=-20.0, roll_deg=30.0)
    assert arm.pose()["pitch_deg"] == pytest.approx(-20.0, abs=1.0)
    assert arm.pose()["roll_deg"] == pytest.approx(30.0, abs=1.0)
    assert arm.state == DeviceState.READY and arm.fault is None


@pytest.mark.parametrize(
    ("target", "reason"),
    [
        ((300.0, 0.0, 5.0), "table clearance"),
        ((700.0, 0.0, 100.0), "beyond the maximum"),
        ((60.0, 0.0, 100.0), "inside the minimum"),
        ((-300.0, 50.0, 100.0), "heading"),
        ((140.0, 0.0, 50.0), "wrist pitch"),
    ],
)
async def test_targets_outside_the_workspace_are_refused_unsent(
    make: MakeRig, target: tuple[float, float, float], reason: str
) -> None:
    emu, arm = await make()
    with pytest.raises(LimitError, match=reason):
        await arm.move_to(*target)
    with pytest.raises(LimitError):
        await arm.move_by(0.0, 0.0, -500.0)
    assert sent(arm, b"MP", b"DW") == []
    assert emu.error_state == 0
    assert arm.fault is None and arm.state == DeviceState.READY


async def test_jaw_width_is_clipped_and_remembered(make: MakeRig) -> None:
    emu, arm = await make()
    result = await arm.set_jaw(40.0)
    assert result.clipped == ["jaw_mm"] and result.sent == {"jaw_mm": 32.0}
    assert sent(arm, b"GW") == [b"GW 32.0\r"]
    result = await arm.set_jaw(-3.0)
    assert result.clipped == ["jaw_mm"] and result.sent == {"jaw_mm": 0.0}
    assert emu.jaw_opening_mm == pytest.approx(0.0)
    result = await arm.set_jaw(20.0)
    assert not result.was_clipped
    assert emu.jaw_opening_mm == pytest.approx(20.0)
    assert arm.jaw_mm == 20.0 and arm.position()["jaw_mm"] == 20.0
    await arm.open_jaw()
    assert emu.jaw_opening_mm == pytest.approx(32.0) and arm.jaw_mm == 32.0

    # An object stops the jaws at 15 mm; the controller keeps what it commanded (G_w).
    def stop(pose: GripperPose, target: float) -> float:
        return 15.0

    emu.world.jaw_stop = stop  # the world says where closing jaws stop
    await arm.close_jaw()
    assert emu.jaw_opening_mm == pytest.approx(15.0)
    assert arm.jaw_mm == 0.0
    assert sent(arm, b"GO", b"GC") == [b"GO\r", b"GC\r"]


async def test_halt_mid_move_stops_the_arm_where_it_is_and_reports_it(make: MakeRig) -> None:
    emu, arm = await make(time_scale=0.1, speed=2)
    move = asyncio.create_task(arm.move_to(400.0, -150.0, 60.0))
    await wait_for(lambda: emu.moving)
    await asyncio.sleep(0.05)
    await arm.halt()
    result = await asyncio.wait_for(move, 1.0)
    assert not emu.moving
    stopped = emu.gripper_pose().position
    assert np.linalg.norm(stopped - [400, -150, 60]) > 20
    # The full target is what was sent; where the arm stopped is what it reached.
    assert result.interrupted
    assert result.sent["x_mm"] == 400.0
    assert result.reached is not None
    np.testing.assert_allclose(
        [result.reached["x_mm"], result.reached["y_mm"], result.reached["z_mm"]], stopped, atol=3.0
    )
    # The halt's error state stays until an explicit reset: nothing clears it on its own.
    n = len(arm.line.tx_log)
    with pytest.raises(NotReady, match="halted"):
        await arm.move_to(300.0, 0.0, 100.0)
    assert arm.line.tx_log[n:] == []  # refused before a byte went out
    assert emu.error_state == 1
    await arm.reset()
    await wait_for(lambda: arm.state == DeviceState.READY)
    assert emu.error_state == 0  # reset() sent RS
    await arm.move_to(300.0, 0.0, 100.0)
    np.testing.assert_allclose(xyz(arm), [300, 0, 100], atol=2.5)


async def test_a_controlled_stop_leaves_the_arm_ready(make: MakeRig) -> None:
    emu, arm = await make(time_scale=0.1, speed=2)
    move = asyncio.create_task(arm.move_to(400.0, -150.0, 60.0))
    await wait_for(lambda: emu.moving)
    await arm.stop()
    assert (await asyncio.wait_for(move, 1.0)).interrupted
    assert arm.fault is None and emu.error_state == 0
    assert sent(arm, b"HL", b"RS")[-2:] == [b"HL\r", b"RS\r"]
    await arm.move_to(300.0, 0.0, 100.0)
    np.testing.assert_allclose(xyz(arm), [300, 0, 100], atol=2.5)


async def test_close_halts_and_leaves_the_unit_clear(make: MakeRig) -> None:
    emu, arm = await make(poll_interval_s=30.0)
    await asyncio.sleep(0.1)  # let the first poll pass
    seen = emu.commands_seen
    await arm.close()
    assert arm.line.tx_log[-2:] == [b"HL\r", b"RS\r"]
    await wait_for(lambda: emu.commands_seen == seen + 2)  # both arrived
    # The next session can home at once: no error state is left behind.
    assert emu.error_state == 0
    assert arm.state == DeviceState.DISCONNECTED


async def test_garbled_reply_is_a_protocol_error(make: MakeRig) -> None:
    emu, arm = await make(poll_interval_s=30.0)
    await asyncio.sleep(0.1)  # let the first poll pass
    emu.faults.set("garbage", count=1)  # hits the MP: noise before ER's "0"
    with pytest.raises(ProtocolError, match="garbled"):
        await arm.move_to(300.0, 0.0, 100.0)
    assert arm.state == DeviceState.FAULTED


async def test_unit_error_is_reported(make: MakeRig) -> None:
    emu, arm = await make(poll_interval_s=30.0)
    await asyncio.sleep(0.1)
    emu.faults.set("error", count=1)  # the unit rejects the MP: ER says 2
    with pytest.raises(DeviceReportedError, match="ER 2"):
        await arm.move_to(300.0, 0.0, 100.0)
    await arm.reset()
    await wait_for(lambda: arm.state == DeviceState.READY)
    await arm.move_to(300.0, 0.0, 100.0)
    assert sent(arm, b"RS") == [b"RS\r"]


async def test_lost_motion_command_is_detected(make: MakeRig) -> None:
    emu, arm = await make(poll_interval_s=30.0)
    await asyncio.sleep(0.1)
    emu.faults.set("no_answer", count=1)  # the MP is swallowed; ER still says 0
    with pytest.raises(DeviceError, match="lost"):
        await arm.move_to(350.0, 0.0, 100.0)
    assert arm.state == DeviceState.FAULTED


@pytest.mark.parametrize(
    ("mode", "count"),
    [
        ("no_answer", None),
        ("garbage", None),
        ("error", None),
        ("delay", None),
        ("disconnect", 1),
        ("disconnect", None),
    ],
)
async def test_fault_latches_reconnects_and_recovers_after_reset(
    make: MakeRig, mode: str, count: int | None
) -> None:
    emu, arm = await make()
    await arm.move_to(300.0, 0.0, 100.0)
    opens = 0
    open_line = arm.line.open

    async def counting_open() -> None:
        nonlocal opens
        opens += 1
        await open_line()

    arm.line.open = counting_open  # type: ignore[method-assign]
    delay_s = 0.5
    emu.faults.set(mode, count=count, delay_s=delay_s)
    with pytest.raises(DeviceError):
        await arm.move_to(320.0, 20.0, 100.0)
    await wait_for(lambda: arm.fault is not None)
    assert arm.state == DeviceState.FAULTED
    # While latched the driver checks the link every 0.5 s: it finds it dead (or the
    # unit still faulty), drops it and keeps reconnecting.
    await asyncio.sleep(0.8)
    emu.faults.clear()
    if mode == "delay":
        await asyncio.sleep(delay_s + 0.2)  # let the unit work off its held-back queue
    await wait_for(lambda: opens >= 1 and arm.connected, timeout=6.0)
    # Connected again, but still latched: no motion until reset.
    assert arm.fault is not None
    with pytest.raises(NotReady):
        await arm.move_to(320.0, 20.0, 100.0)
    if mode == "disconnect":
        assert not emu.homed  # the drop was a power cycle: the unit needs NT again
    await arm.reset()
    await wait_for(lambda: arm.state == DeviceState.READY, timeout=6.0)
    assert emu.homed
    await arm.move_to(320.0, 20.0, 100.0)
    np.testing.assert_allclose(xyz(arm), [320, 20, 100], atol=2.5)
    assert arm.fault is None and emu.error_state == 0
