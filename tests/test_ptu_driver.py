"""The PTU driver against the emulator, over a real pty: learning, motion, modes, faults."""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from pathlib import Path
from typing import Any

import pytest
from ptu_helpers import RawPort, running_ptu, wait_until

from server.devices.errors import (
    DeviceError,
    DeviceReportedError,
    LimitError,
    NotReady,
    ProtocolError,
)
from server.devices.events import DeviceState
from server.devices.ptu.dperception.config import PtuConfig
from server.devices.ptu.dperception.driver import PanTiltUnit
from server.devices.ptu.dperception.replies import Reply, classify
from server.devices.serial_line import SerialConfig
from server.sim.emulators.ptu import PtuEmulator

RES = math.radians(185.1428 / 3600)
Rig = tuple[PtuEmulator, PanTiltUnit]
MakeRig = Callable[..., Awaitable[Rig]]


@pytest.fixture
async def make(tmp_path: Path) -> AsyncIterator[MakeRig]:
    """Start an emulator and a driver on it; ``setup`` bytes go to the unit first."""
    count = iter(range(100))
    async with contextlib.AsyncExitStack() as stack:

        async def _make(
            time_scale: float = 0.0,
            setup: bytes = b"",
            emu_kwargs: dict[str, float] | None = None,
            **cfg: Any,
        ) -> Rig:
            path = tmp_path / f"ptu{next(count)}"
            emu = await stack.enter_async_context(
                running_ptu(path, time_scale, **(emu_kwargs or {}))
            )
            if setup:
                raw = await RawPort.open(emu.path)
                raw.send(setup)
                await raw.read_for(0.05)
                await raw.close()
            options: dict[str, Any] = {"timeout_s": 0.3, "poll_interval_s": 0.05, **cfg}
            ptu = PanTiltUnit("ptu_test", PtuConfig(serial=SerialConfig(emu.path), **options))
            await ptu.start()
            stack.push_async_callback(ptu.close)
            await wait_until(lambda: ptu.state == DeviceState.READY)
            return emu, ptu

        yield _make


def sent(ptu: PanTiltUnit) -> list[bytes]:
    return list(ptu.line.tx_log)


# -- reply parsing --------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("line", "text", "number"),
    [
        ("PP * 1000", "1000", 1000.0),
        ("* 1000", "1000", 1000.0),
        ("PP * Current Pan position is -1000", "Current Pan position is -1000", -1000.0),
        ("* Current Pan position is -1000", "Current Pan position is -1000", -1000.0),
    ],
)
def test_replies_parse_in_every_mode(line: str, text: str, number: float) -> None:
    reply = classify("PP ", line, query=True)
    assert reply is not None
    assert reply.ok
    assert reply.text == text
    assert reply.number() == number


def parsed(sent: str, line: str, query: bool = True) -> Reply:
    reply = classify(sent, line, query)
    assert reply is not None
    return reply


def test_reply_classification() -> None:
    assert parsed("PR ", "PR * 185.1428 seconds arc per position").number() == 185.1428
    assert parsed("PA ", "* Pan acceleration is 2000 positions/sec^2").number() == 2000
    error = parsed("PP4000 ", "PP4000 ! Maximum allowable Pan position is 3090", False)
    assert not error.ok
    assert error.text == "Maximum allowable Pan position is 3090"
    assert parsed("R ", "R !T!T!P!P*", False) == parsed("R ", "!T!T!P!P*", False)
    assert parsed("R ", "!T!T!P!P*", False).ok
    # Strays: a halt's answer, with and without echo, while a query's result is due.
    assert classify("PP ", "H *", True) is None
    assert classify("PP ", "*", True) is None
    assert classify("PP ", "TP * 5", True) is None
    with pytest.raises(ProtocolError):
        classify("PP ", "Current Pan position is 5", True)
    with pytest.raises(ProtocolError):
        classify("PP ", "PP ? 5", True)
    with pytest.raises(ProtocolError):
        parsed("PP ", "PP * Current Pan position is", True).number()


# -- connect, motion --------------------------------------------------------------------------


async def test_connect_learns_the_unit(make: MakeRig) -> None:
    emu, ptu = await make(setup=b"PXU2000 TNU-500 ")
    info = ptu.info()
    assert info["resolution_rad"] == {"pan": pytest.approx(RES), "tilt": pytest.approx(RES)}
    assert info["limits_positions"] == {"pan": (-3090, 2000), "tilt": (-500, 604)}
    assert info["speed_bounds_positions_s"] == {"pan": (10, 6000), "tilt": (10, 6000)}
    lo, hi = ptu.limits_rad()["pan"]
    assert lo == pytest.approx(-3090 * RES)
    assert hi == pytest.approx(2000 * RES)
    assert ptu.homed
    assert ptu.position() == {"pan_deg": 0.0, "tilt_deg": 0.0}
    assert emu.echo and not emu.verbose  # the driver's preferred mode
    # Speeds and accelerations come from the config, converted to positions.
    assert b"PS1167 " in sent(ptu)
    assert b"TA5833 " in sent(ptu)


async def test_connect_leaves_slaved_and_velocity_modes(make: MakeRig) -> None:
    emu, ptu = await make(setup=b"S CV ")
    assert not emu.slaved
    assert not emu.velocity_mode
    assert b"CI " in sent(ptu)
    await ptu.move_to(math.radians(10), 0.0)
    assert emu.pan.position() == round(math.radians(10) / RES)


async def test_moves_in_radians(make: MakeRig) -> None:
    emu, ptu = await make()
    result = await ptu.move_to(math.radians(45), math.radians(-20))
    assert emu.pan.position() == round(math.radians(45) / RES)
    assert emu.tilt.position() == round(math.radians(-20) / RES)
    assert result.clipped == []
    assert result.sent["pan_rad"] == pytest.approx(math.radians(45), abs=RES / 2)
    pan, tilt = ptu.angles()
    assert pan == pytest.approx(emu.pan.position() * RES)
    assert tilt == pytest.approx(emu.tilt.position() * RES)
    assert ptu.position()["pan_deg"] == pytest.approx(45, abs=0.03)
    result = await ptu.move_by(math.radians(-5), math.radians(2))
    assert ptu.position()["pan_deg"] == pytest.approx(40, abs=0.06)
    assert ptu.position()["tilt_deg"] == pytest.approx(-18, abs=0.06)
    assert result.requested["pan_rad"] == pytest.approx(math.radians(40), abs=RES)


async def test_targets_outside_the_limits_are_clipped(make: MakeRig) -> None:
    emu, ptu = await make()
    result = await ptu.move_to(math.radians(200), math.radians(-10))
    assert result.clipped == ["pan_rad"]
    assert result.requested["pan_rad"] == math.radians(200)
    assert result.sent["pan_rad"] == pytest.approx(3090 * RES)
    assert emu.pan.position() == 3090
    result = await ptu.move_by(0.0, math.radians(-90))
    assert result.clipped == ["tilt_rad"]
    assert emu.tilt.position() == -907
    assert ptu.state == DeviceState.READY  # clipping is no fault


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
async def test_non_finite_targets_are_refused(make: MakeRig, bad: float) -> None:
    emu, ptu = await make()
    before = len(sent(ptu))
    with pytest.raises(LimitError):
        await ptu.move_to(bad, 0.0)
    with pytest.raises(LimitError):
        await ptu.move_by(0.0, bad)
    moves = [c for c in sent(ptu)[before:] if c[:2] in (b"PP", b"TP") and c[2:] != b" "]
    assert moves == []
    assert emu.pan.position() == 0
    assert ptu.fault is None
    assert ptu.state == DeviceState.READY


@pytest.mark.parametrize("set_mode", [True, False], ids=["set-mode", "as-found"])
@pytest.mark.parametrize(
    "setup",
    [b"", b"ED ", b"FT ", b"ED FT "],
    ids=["echo-verbose", "verbose", "echo-terse", "terse"],
)
async def test_every_echo_and_feedback_mode(make: MakeRig, setup: bytes, set_mode: bool) -> None:
    emu, ptu = await make(setup=setup, set_mode=set_mode)
    if set_mode:
        assert (emu.echo, emu.verbose) == (True, False)
    else:
        assert emu.echo == (b"ED" not in setup)
        assert emu.verbose == (b"FT" not in setup)
        assert not any(c in (b"EE ", b"ED ", b"FT ", b"FV ") for c in sent(ptu))
    assert ptu.info()["limits_positions"] == {"pan": (-3090, 3090), "tilt": (-907, 604)}
    await ptu.move_to(math.radians(-30), math.radians(10))
    assert emu.pan.position() == round(math.radians(-30) / RES)
    assert ptu.position()["tilt_deg"] == pytest.approx(10, abs=0.03)
    assert ptu.fault is None


async def test_wait_returns_when_the_unit_has_stopped(make: MakeRig) -> None:
    emu, ptu = await make(time_scale=0.02)
    t0 = time.monotonic()
    await ptu.move_to(math.radians(90), 0.0)
    # 1750 positions at 1167 positions/s and 5833 positions/s^2: 1.7 s, 34 ms at 0.02.
    assert time.monotonic() - t0 > 0.03
    assert not emu.pan.moving()
    assert emu.pan.position() == 1750
    assert ptu.angles()[0] == pytest.approx(1750 * RES)


async def test_move_without_wait(make: MakeRig) -> None:
    emu, ptu = await make(time_scale=0.1)
    await ptu.move_to(math.radians(-150), 0.0, wait=False)  # 0.27 s
    assert emu.pan.moving()
    await wait_until(lambda: not emu.pan.moving())
    await wait_until(lambda: ptu.position()["pan_deg"] == pytest.approx(-150, abs=0.03))
    assert ptu.state == DeviceState.READY


async def test_halt_mid_move(make: MakeRig) -> None:
    emu, ptu = await make(time_scale=0.1)
    # 2917 positions: about 2.7 device s, 0.27 s wall.
    move = asyncio.create_task(ptu.move_to(math.radians(150), 0.0))
    await asyncio.sleep(0.08)
    assert emu.pan.moving()
    t0 = time.monotonic()
    await ptu.halt()
    await asyncio.wait_for(move, 1.0)
    assert time.monotonic() - t0 < 0.5
    assert not emu.pan.moving()
    stopped = emu.pan.position()
    assert 0 < stopped < 2900
    assert ptu.angles()[0] == pytest.approx(stopped * RES)
    assert ptu.fault is None
    await ptu.move_to(0.0, 0.0)  # the halt left the line clean
    assert emu.pan.position() == 0


async def test_reset_on_home_recalibrates(make: MakeRig) -> None:
    emu, ptu = await make(
        time_scale=0.005,
        setup=b"PP800 TP-100 ",
        emu_kwargs={"pan_zero_rad": 0.01},
        reset_on_home=True,
    )
    assert b"R " in sent(ptu)
    assert ptu.position() == {"pan_deg": 0.0, "tilt_deg": 0.0}
    assert emu.pan_rad() == pytest.approx(0.01)


async def test_without_reset_homing_only_reads_the_position(make: MakeRig) -> None:
    emu, ptu = await make(setup=b"PP800 ")
    assert b"R " not in sent(ptu)
    assert emu.pan.position() == 800
    assert ptu.position()["pan_deg"] == pytest.approx(800 * math.degrees(RES))


# -- faults -------------------------------------------------------------------------------------

FAULT_MESSAGES = {
    "no_answer": ("no reply",),
    "garbage": ("garbled", "no reply", "unparsable"),
    "delay": ("no reply",),
    "error": ("Illegal Command",),
    "disconnect": ("failed", "closed", "not connected"),
}


@pytest.mark.parametrize(
    ("mode", "count"),
    [
        ("no_answer", 1),
        ("no_answer", None),
        ("garbage", 1),
        ("delay", 1),
        ("error", 1),
        ("disconnect", 1),
        ("disconnect", None),
    ],
)
async def test_fault_latches_reconnects_and_needs_a_reset(
    make: MakeRig, mode: str, count: int | None
) -> None:
    emu, ptu = await make()
    emu.faults.set(mode, count=count, delay_s=0.6)
    await wait_until(lambda: ptu.state == DeviceState.FAULTED)
    assert ptu.fault is not None
    assert any(m in ptu.fault for m in FAULT_MESSAGES[mode]), ptu.fault
    with pytest.raises(NotReady):
        await ptu.move_to(0.1, 0.0)
    await wait_until(lambda: not ptu.connected)  # the idle poll met the fault: link dropped
    if count is None:
        await asyncio.sleep(0.3)
        assert not ptu.connected  # it cannot come back while the fault lasts
        emu.faults.clear()
    await wait_until(lambda: ptu.connected, timeout=5.0)  # back on its own
    await asyncio.sleep(0.1)
    assert ptu.state == DeviceState.FAULTED  # but the latch holds until reset
    with pytest.raises(NotReady):
        await ptu.move_to(0.1, 0.0)
    assert emu.pan.position() == 0
    await ptu.reset()
    await wait_until(lambda: ptu.state == DeviceState.READY, timeout=5.0)
    assert ptu.fault is None
    await ptu.move_to(math.radians(20), math.radians(-5))
    assert emu.pan.position() == round(math.radians(20) / RES)
    assert ptu.position()["tilt_deg"] == pytest.approx(-5, abs=0.03)


async def test_fault_during_a_move_is_raised_and_latched(make: MakeRig) -> None:
    emu, ptu = await make(poll_interval_s=30.0)  # no idle poll to meet the fault first
    emu.faults.set("error", count=1)
    with pytest.raises(DeviceReportedError, match="Illegal Command"):
        await ptu.move_to(math.radians(10), 0.0)
    assert ptu.state == DeviceState.FAULTED
    with pytest.raises(NotReady):
        await ptu.move_to(math.radians(10), 0.0)
    await ptu.reset()
    assert ptu.state == DeviceState.READY  # still connected and homed: no re-homing
    await ptu.move_to(math.radians(10), 0.0)
    assert emu.pan.position() == round(math.radians(10) / RES)


async def test_timeout_during_a_move(make: MakeRig) -> None:
    emu, ptu = await make(poll_interval_s=30.0)
    emu.faults.set("no_answer", count=1)
    with pytest.raises(DeviceError, match="no reply"):
        await ptu.move_to(math.radians(10), 0.0)
    assert ptu.state == DeviceState.FAULTED
    assert "no reply" in (ptu.fault or "")


async def test_short_delay_is_no_fault(make: MakeRig) -> None:
    emu, ptu = await make()
    emu.faults.set("delay", count=3, delay_s=0.1)
    await ptu.move_to(math.radians(5), 0.0)
    assert ptu.fault is None
    assert emu.pan.position() == round(math.radians(5) / RES)
