"""Conformance of the ISEL stand emulator, byte for byte, over a real pty."""

from __future__ import annotations

import asyncio
import time
from collections.abc import AsyncIterator, Awaitable, Callable
from pathlib import Path

import pytest
import pytest_asyncio

from server.devices.errors import DeviceDisconnected, DeviceTimeout
from server.devices.serial_line import SerialConfig, SerialLine, read_exactly
from server.sim.clock import SimClock
from server.sim.emulators.isel import IselEmulator
from server.sim.emulators.isel_protocol import BREAK

Rig = tuple[IselEmulator, SerialLine]
MakeRig = Callable[..., Awaitable[Rig]]
ZERO_POSITION = b"0" + b"0" * 18


@pytest_asyncio.fixture
async def make(tmp_path: Path) -> AsyncIterator[MakeRig]:
    opened: list[tuple[IselEmulator, list[SerialLine]]] = []

    async def _make(
        time_scale: float = 0.0, start_mm: tuple[float, float, float] = (100.0, 100.0, 300.0)
    ) -> Rig:
        emu = IselEmulator(SimClock(time_scale), start_mm=start_mm)
        path = await emu.start(tmp_path / f"isel{len(opened)}")
        line = SerialLine(SerialConfig(port=path))
        await line.open()
        opened.append((emu, [line]))
        return emu, line

    yield _make
    for emu, lines in opened:
        for line in lines:
            await line.close()
        await emu.close()


async def ask(line: SerialLine, cmd: bytes, n: int = 1, timeout: float = 1.0) -> bytes:
    reply = await line.transact(cmd, read_exactly(n), timeout)
    assert reply is not None
    return reply


async def ready(
    make: MakeRig,
    time_scale: float = 0.0,
    start_mm: tuple[float, float, float] = (100.0, 100.0, 300.0),
) -> Rig:
    """An initialised and referenced stand."""
    emu, line = await make(time_scale, start_mm)
    assert await ask(line, b"@07\r") == b"0"
    assert await ask(line, b"@0R7\r", timeout=5.0) == b"0"
    return emu, line


def counters(reply: bytes) -> list[int]:
    assert len(reply) == 19 and reply[:1] == b"0"
    vals = [int(reply[1 + 6 * i : 7 + 6 * i], 16) for i in range(3)]
    return [v - (1 << 24) if v & 0x800000 else v for v in vals]


# -- init and referencing -------------------------------------------------------------------


async def test_commands_before_init_reply_4_and_init_replies_0(make: MakeRig) -> None:
    emu, line = await make()
    assert await ask(line, b"@0P\r") == b"4"
    assert await ask(line, b"@0R7\r") == b"4"
    assert await ask(line, b"@0A100,1000,0,1000,0,1000\r") == b"4"
    assert await ask(line, b"@05\r") == b"3"  # this controller drives exactly 3 axes
    assert await ask(line, b"@07\r") == b"0"
    # The counter reads 0 at power-up wherever the carriages are.
    assert await ask(line, b"@0P\r", 19) == ZERO_POSITION
    assert emu.axes_mm() == (100.0, 100.0, 300.0)


async def test_move_before_reference_replies_R_and_does_not_move(make: MakeRig) -> None:
    emu, line = await make()
    assert await ask(line, b"@07\r") == b"0"
    assert await ask(line, b"@0A100,1000,0,1000,0,1000\r") == b"R"
    assert await ask(line, b"@0M0,1000,0,1000,0,1000\r") == b"R"
    assert emu.axes_mm() == (100.0, 100.0, 300.0)
    assert emu.referenced == (False, False, False)


async def test_reference_run_drives_every_axis_to_its_switch(make: MakeRig) -> None:
    emu, line = await make(start_mm=(12.5, 200.0, 640.0))
    assert await ask(line, b"@07\r") == b"0"
    assert await ask(line, b"@0d2000,2000,2000\r") == b"0"
    assert await ask(line, b"@0R7\r") == b"0"
    assert emu.axes_mm() == (0.0, 0.0, 0.0)
    assert emu.referenced == (True, True, True)
    assert await ask(line, b"@0P\r", 19) == ZERO_POSITION


async def test_partial_reference_run_by_axis_bits(make: MakeRig) -> None:
    emu, line = await make()
    assert await ask(line, b"@07\r") == b"0"
    assert await ask(line, b"@0R4\r") == b"0"  # z only
    assert emu.axes_mm() == (100.0, 100.0, 0.0)
    assert emu.referenced == (False, False, True)
    assert await ask(line, b"@0A0,1000,0,1000,100,1000\r") == b"R"  # x, y still unknown
    assert await ask(line, b"@0R3\r") == b"0"  # x and y
    assert emu.referenced == (True, True, True)
    assert await ask(line, b"@0A0,1000,0,1000,100,1000\r") == b"0"
    assert emu.axes_mm() == (0.0, 0.0, 1.0)


# -- moves and positions --------------------------------------------------------------------


async def test_absolute_and_relative_moves(make: MakeRig) -> None:
    emu, line = await ready(make)
    assert await ask(line, b"@0M10000,4000,20000,4000,30000,4000\r") == b"0"
    assert emu.axes_mm() == (100.0, 200.0, 300.0)
    assert await ask(line, b"@0P\r", 19) == b"0" + b"002710" + b"004E20" + b"007530"
    assert await ask(line, b"@0A-5000,4000,0,30,1000,4000\r") == b"0"
    assert emu.axes_mm() == (50.0, 200.0, 310.0)
    assert counters(await ask(line, b"@0P\r", 19)) == [5000, 20000, 31000]


async def test_eight_number_form(make: MakeRig) -> None:
    emu, line = await ready(make)
    # Relative: the 4th pair is the second z slot, run after the first part.
    assert await ask(line, b"@0A1000,2000,0,2000,500,2000,-200,1000\r") == b"0"
    assert emu.axes_mm() == (10.0, 0.0, 3.0)
    # Absolute: the 4th pair is accepted and ignored (docs/rig.md's trailing ",0,30").
    assert await ask(line, b"@0M2000,2000,3000,2000,4000,2000,0,30\r") == b"0"
    assert emu.axes_mm() == (20.0, 30.0, 40.0)


async def test_virtual_zero_and_negative_twos_complement(make: MakeRig) -> None:
    emu, line = await ready(make)
    assert await ask(line, b"@0M10000,4000,5000,4000,20000,4000\r") == b"0"
    assert await ask(line, b"@0n7\r") == b"0"
    assert await ask(line, b"@0P\r", 19) == ZERO_POSITION
    assert await ask(line, b"@0A-1000,4000,-1,4000,0,4000\r") == b"0"
    # -1000 = 0xFFFC18 and -1 = 0xFFFFFF in 24-bit two's complement.
    assert await ask(line, b"@0P\r", 19) == b"0FFFC18FFFFFF000000"
    # The carriages are measured from the switches, not from the virtual zero.
    assert emu.axes_mm() == (90.0, 49.99, 200.0)
    # A virtual zero on one axis leaves the others' counters alone.
    assert await ask(line, b"@0n4\r") == b"0"
    assert counters(await ask(line, b"@0P\r", 19)) == [-1000, -1, 0]


async def test_handshake_only_after_the_motion_has_finished(make: MakeRig) -> None:
    scale = 0.05
    emu, line = await ready(make, scale, (0.0, 0.0, 0.0))
    # 100 mm at 50 mm/s with the 200 mm/s^2 ramp: 0.5 s of ramps + 1.75 s cruise.
    device_s = 2.25
    t0 = time.monotonic()
    move = asyncio.create_task(ask(line, b"@0M10000,5000,0,5000,0,5000\r", timeout=5.0))
    await asyncio.sleep(device_s * scale / 2)
    assert not move.done()  # no handshake while moving
    assert 10.0 < emu.axes_mm()[0] < 90.0
    assert await move == b"0"
    # Not before the motion's device time has passed; and when it comes, the carriage is
    # there (where it is tells the device's time, however loaded the machine).
    assert time.monotonic() - t0 >= 0.95 * device_s * scale
    assert emu.axes_mm()[0] == 100.0


# -- error characters ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("cmd", "code"),
    [
        (b"@0X\r", b"5"),  # unknown command
        (b"hello\r", b"5"),
        (b"@0\r", b"5"),
        (b"@0A1,2,3\r", b"7"),
        (b"@0A1,2,3,4,5,6,7\r", b"7"),
        (b"@0d100,100\r", b"7"),
        (b"@0P1\r", b"7"),
        (b"@0A1,2000,2,2000,x,2000\r", b"1"),
        (b"@07a\r", b"1"),
        (b"@0A100,20,0,1000,0,1000\r", b"D"),  # 20 steps/s: below the minimum
        (b"@0A100,1000,0,1000,0,20000\r", b"D"),
        (b"@0d50000,100,100\r", b"D"),
        (b"@0R0\r", b"4"),
        (b"@0R8\r", b"4"),
    ],
)
async def test_error_characters(make: MakeRig, cmd: bytes, code: bytes) -> None:
    emu, line = await ready(make)
    assert await ask(line, cmd) == code
    assert emu.axes_mm() == (0.0, 0.0, 0.0)  # nothing moved


async def test_target_outside_travel_runs_to_the_limit_switch(make: MakeRig) -> None:
    emu, line = await ready(make)
    assert await ask(line, b"@0M40000,4000,1000,4000,0,4000\r") == b"2"
    assert emu.axes_mm() == (315.0, 10.0, 0.0)  # like the hardware: stopped at the switch
    assert emu.referenced == (False, False, False)
    assert await ask(line, b"@0A-100,4000,0,4000,0,4000\r") == b"R"  # must re-reference
    assert await ask(line, b"@0R7\r") == b"0"
    assert await ask(line, b"@0A-100,4000,0,4000,0,4000\r") == b"2"  # past the 0 switch
    assert emu.axes_mm() == (0.0, 0.0, 0.0)


async def test_limit_switch_stops_every_axis_at_once(make: MakeRig) -> None:
    scale = 0.02
    emu, line = await ready(make, scale, (0.0, 0.0, 0.0))
    # z trips at 800 mm after ~8 s of device time; x (slow) is then still under way.
    reply = await ask(line, b"@0M30000,1000,0,1000,90000,10000\r", timeout=5.0)
    assert reply == b"2"
    x, _, z = emu.axes_mm()
    assert z == 800.0
    assert 60.0 < x < 100.0
    await asyncio.sleep(0.05)
    assert emu.axes_mm()[0] == x  # and it does not creep on


async def test_other_device_number_is_ignored(make: MakeRig) -> None:
    _, line = await ready(make)
    with pytest.raises(DeviceTimeout):
        await ask(line, b"@1P\r", timeout=0.2)
    assert await ask(line, b"@0P\r", 19) == ZERO_POSITION


async def test_lf_and_crlf_endings_are_tolerated(make: MakeRig) -> None:
    _, line = await ready(make)
    assert await ask(line, b"@0P\n", 19) == ZERO_POSITION
    # CR LF is one command: exactly one reply, no stray one for the LF.
    assert await ask(line, b"@0M100,1000,0,1000,0,1000\r\n") == b"0"
    assert await ask(line, b"@0P\r", 19) == b"0000064000000000000"


# -- stop ------------------------------------------------------------------------------------------


async def test_break_stops_a_move_and_its_reply_is_F(make: MakeRig) -> None:
    scale = 0.05
    emu, line = await ready(make, scale, (0.0, 0.0, 0.0))
    # 300 mm at 20 mm/s: 15 s of device time, 0.75 s wall.
    move = asyncio.create_task(ask(line, b"@0M30000,2000,0,2000,0,2000\r", timeout=5.0))
    await asyncio.sleep(0.15)
    line.send_urgent(BREAK)
    assert await move == b"F"
    # Stopped short of the target and standing: the break ended the motion, not its end.
    x = emu.axes_mm()[0]
    assert 10.0 < x < 200.0
    await asyncio.sleep(0.1)
    assert emu.axes_mm()[0] == x
    await asyncio.sleep(0.05)
    assert emu.axes_mm()[0] == x  # halted, not decelerating on
    assert counters(await ask(line, b"@0P\r", 19))[0] == round(x * 100)
    # Still referenced: the next move runs (the counter stayed true).
    assert await ask(line, b"@0M0,10000,0,10000,0,10000\r", timeout=5.0) == b"0"


async def test_break_while_idle_replies_nothing_and_changes_nothing(make: MakeRig) -> None:
    emu, line = await ready(make)
    line.send_urgent(BREAK)
    with pytest.raises(DeviceTimeout):
        await ask(line, b"", timeout=0.2)  # nothing sent, nothing comes back
    assert await ask(line, b"@0M100,1000,0,1000,0,1000\r") == b"0"
    assert emu.axes_mm() == (1.0, 0.0, 0.0)


async def test_break_during_reference_run_leaves_axes_unreferenced(make: MakeRig) -> None:
    emu, line = await make(0.05, start_mm=(50.0, 50.0, 100.0))
    assert await ask(line, b"@07\r") == b"0"
    ref = asyncio.create_task(ask(line, b"@0R7\r", timeout=5.0))
    await asyncio.sleep(0.1)  # z (first) is on its way down
    line.send_urgent(BREAK)
    assert await ref == b"F"
    assert emu.referenced == (False, False, False)
    assert 0.0 < emu.axes_mm()[2] < 100.0
    assert await ask(line, b"@0A100,1000,0,1000,0,1000\r") == b"R"


# -- fault switches --------------------------------------------------------------------------


async def test_fault_no_answer_with_count(make: MakeRig) -> None:
    emu, line = await ready(make)
    emu.faults.set("no_answer", count=1)
    with pytest.raises(DeviceTimeout):
        await ask(line, b"@0M100,1000,0,1000,0,1000\r", timeout=0.2)
    assert emu.axes_mm() == (0.0, 0.0, 0.0)  # swallowed, not executed
    assert await ask(line, b"@0P\r", 19) == ZERO_POSITION


async def test_fault_garbage_with_count(make: MakeRig) -> None:
    emu, line = await ready(make)
    emu.faults.set("garbage", count=1)
    junk = await ask(line, b"@0M100,1000,0,1000,0,1000\r", 7)
    assert junk[:1] not in b"0123456789DFR"  # no valid reply character first
    assert emu.axes_mm() == (0.0, 0.0, 0.0)
    assert await ask(line, b"@0P\r", 19) == ZERO_POSITION


async def test_fault_error_with_count(make: MakeRig) -> None:
    emu, line = await ready(make)
    emu.faults.set("error", count=2)
    assert await ask(line, b"@0M100,1000,0,1000,0,1000\r") == b"9"
    assert await ask(line, b"@0P\r") == b"9"
    assert emu.axes_mm() == (0.0, 0.0, 0.0)
    assert await ask(line, b"@0P\r", 19) == ZERO_POSITION


async def test_fault_delay_with_count(make: MakeRig) -> None:
    emu, line = await ready(make)
    emu.faults.set("delay", count=1, delay_s=0.2)
    t0 = time.monotonic()
    assert await ask(line, b"@0M100,1000,0,1000,0,1000\r") == b"0"
    assert time.monotonic() - t0 >= 0.2
    assert emu.axes_mm() == (1.0, 0.0, 0.0)  # executed, only late
    assert emu.faults.active is None  # the count is spent: the next reply is not held
    assert await ask(line, b"@0P\r", 19) == b"0000064000000000000"


@pytest.mark.parametrize("mode", ["no_answer", "garbage", "error", "delay"])
async def test_faults_until_cleared(make: MakeRig, mode: str) -> None:
    emu, line = await ready(make)
    emu.faults.set(mode, delay_s=0.3)
    for _ in range(2):  # persists over commands
        if mode == "error":
            assert await ask(line, b"@0P\r") == b"9"
        elif mode == "garbage":
            assert (await ask(line, b"@0P\r", 7))[:1] not in b"0123456789DFR"
        elif mode == "delay":
            t0 = time.monotonic()
            assert await ask(line, b"@0P\r", 19) == ZERO_POSITION
            assert time.monotonic() - t0 >= 0.3
        else:
            with pytest.raises(DeviceTimeout):
                await ask(line, b"@0P\r", 19, timeout=0.15)
    emu.faults.clear()
    assert emu.faults.active is None
    assert await ask(line, b"@0P\r", 19) == ZERO_POSITION


async def reconnect(emu: IselEmulator, tmp_line: SerialLine) -> SerialLine:
    await tmp_line.close()
    line = SerialLine(SerialConfig(port=emu.path))
    await line.open()
    return line


async def test_fault_disconnect_with_count_is_a_power_cycle(make: MakeRig) -> None:
    emu, line = await ready(make)
    assert await ask(line, b"@0M1000,4000,2000,4000,3000,4000\r") == b"0"
    emu.faults.set("disconnect", count=1)
    with pytest.raises(DeviceDisconnected):
        await ask(line, b"@0P\r", 19)
    line = await reconnect(emu, line)  # back at once, same path
    try:
        assert await ask(line, b"@0P\r") == b"4"  # not initialised any more
        assert await ask(line, b"@07\r") == b"0"
        assert await ask(line, b"@0P\r", 19) == ZERO_POSITION  # counter restarted
        assert emu.axes_mm() == (10.0, 20.0, 30.0)  # the carriages did not move
        assert await ask(line, b"@0A100,1000,0,1000,0,1000\r") == b"R"
        assert await ask(line, b"@0R7\r") == b"0"
        assert await ask(line, b"@0A100,1000,0,1000,0,1000\r") == b"0"
        assert emu.axes_mm() == (1.0, 0.0, 0.0)
    finally:
        await line.close()


async def test_fault_disconnect_until_cleared(make: MakeRig) -> None:
    emu, line = await ready(make)
    emu.faults.set("disconnect")
    with pytest.raises(DeviceDisconnected):
        await ask(line, b"@0P\r", 19)
    await line.close()
    await asyncio.sleep(0.1)
    with pytest.raises(DeviceDisconnected):  # away while the switch is set
        await SerialLine(SerialConfig(port=emu.path)).open()
    emu.faults.clear()
    await asyncio.sleep(0.15)
    line = SerialLine(SerialConfig(port=emu.path))
    await line.open()
    try:
        assert await ask(line, b"@07\r") == b"0"
        assert await ask(line, b"@0M100,1000,0,1000,0,1000\r") == b"R"
        assert await ask(line, b"@0R7\r") == b"0"
        assert await ask(line, b"@0M100,1000,0,1000,0,1000\r") == b"0"
    finally:
        await line.close()
