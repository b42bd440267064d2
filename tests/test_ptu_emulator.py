"""Conformance of the PTU-46 emulator, byte for byte, over a real pty."""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import AsyncIterator
from pathlib import Path

import pytest
import serial
from ptu_helpers import RawPort, running_ptu

from server.sim.emulators.ptu import PtuEmulator

RES_RAD = math.radians(185.1428 / 3600)
# PS1000 PA2000 from rest: 0.5 s up, 0.5 s down, 1.5 s cruise for 2000 positions.
MOVE_2000_S = 2.5
SLOW = 0.08  # time_scale of the timing tests: that move takes 0.2 s


@pytest.fixture
async def emu(tmp_path: Path) -> AsyncIterator[PtuEmulator]:
    async with running_ptu(tmp_path / "ptu") as e:
        yield e


@pytest.fixture
async def slow_emu(tmp_path: Path) -> AsyncIterator[PtuEmulator]:
    """12.5 times real time."""
    async with running_ptu(tmp_path / "ptu", time_scale=SLOW) as e:
        yield e


@pytest.fixture
async def port(emu: PtuEmulator) -> AsyncIterator[RawPort]:
    p = await RawPort.open(emu.path)
    yield p
    await p.close()


@pytest.fixture
async def slow_port(slow_emu: PtuEmulator) -> AsyncIterator[RawPort]:
    p = await RawPort.open(slow_emu.path)
    yield p
    await p.close()


async def value(port: RawPort, query: bytes) -> int:
    """A terse query's value, whatever the echo mode."""
    line = await port.ask(query)
    return int(line.rsplit(b"*", 1)[1])


# -- framing, echo, modes ---------------------------------------------------------------------


async def test_power_up_is_verbose_with_echo(port: RawPort) -> None:
    assert await port.ask(b"E ") == b"E * Echoing ON\r\n"
    assert await port.ask(b"F ") == b"F * ASCII verbose mode\r\n"
    assert await port.ask(b"V ") == (
        b"V * Pan-Tilt Controller v2.0.4, (C)2010 Directed Perception, Inc., "
        b"All Rights Reserved\r\n"
    )
    assert await port.ask(b"L ") == b"L * Limit bounds are ENABLED (soft limits enabled)\r\n"
    assert await port.ask(b"C ") == b"C * Independent speed control mode\r\n"


async def test_echo_repeats_the_command_as_received(port: RawPort) -> None:
    assert await port.ask(b"ED ") == b"ED *\r\n"  # echoed: echo was on when it arrived
    assert await port.ask(b"E ") == b"* Echoing OFF\r\n"
    assert await port.ask(b"PP100 ") == b"*\r\n"
    assert await port.ask(b"EE ") == b"*\r\n"  # not echoed: echo was off when it arrived
    assert await port.ask(b"E ") == b"E * Echoing ON\r\n"
    assert await port.ask(b"PP1000 ") == b"PP1000 *\r\n"


async def test_delimiters_case_and_stray_bytes(port: RawPort) -> None:
    assert await port.ask(b"pp1000 ") == b"pp1000 *\r\n"
    assert await port.ask(b"PP\r") == b"PP\r* Current Pan position is 1000\r\n"
    assert await port.ask(b"\npP\r\n") == b"pP\r* Current Pan position is 1000\r\n"
    # Stray delimiters are no commands; several commands may come in one write.
    port.send(b"  TP-200  TP ")
    assert await port.line() == b"TP-200 *\r\n"
    assert await port.line() == b"TP * Current Tilt position is -200\r\n"
    assert await port.read_for(0.05) == b""


async def test_terse_and_verbose_switch(port: RawPort) -> None:
    assert await port.ask(b"FT ") == b"FT *\r\n"
    assert await port.ask(b"F ") == b"F * ASCII terse mode\r\n"
    assert await port.ask(b"PP ") == b"PP * 0\r\n"
    assert await port.ask(b"FV ") == b"FV *\r\n"
    assert await port.ask(b"PP ") == b"PP * Current Pan position is 0\r\n"


QUERIES = [
    (b"PP", "Current Pan position is 0", "0"),
    (b"TP", "Current Tilt position is 0", "0"),
    (b"PO", "Target Pan position is 0", "0"),
    (b"TO", "Target Tilt position is 0", "0"),
    (b"PS", "Target Pan speed is 1000 positions/sec", "1000"),
    (b"TS", "Target Tilt speed is 1000 positions/sec", "1000"),
    (b"PA", "Pan acceleration is 2000 positions/sec^2", "2000"),
    (b"TA", "Tilt acceleration is 2000 positions/sec^2", "2000"),
    (b"PB", "Current Pan base speed is 100 positions/sec", "100"),
    (b"TB", "Current Tilt base speed is 100 positions/sec", "100"),
    (b"PU", "Maximum Pan speed is 6000 positions/sec", "6000"),
    (b"TU", "Maximum Tilt speed is 6000 positions/sec", "6000"),
    (b"PL", "Minimum Pan speed is 10 positions/sec", "10"),
    (b"TL", "Minimum Tilt speed is 10 positions/sec", "10"),
    (b"PD", "Current Pan speed is 0 positions/sec", "0"),
    (b"TD", "Current Tilt speed is 0 positions/sec", "0"),
    (b"PN", "Minimum Pan position is -3090", "-3090"),
    (b"PX", "Maximum Pan position is 3090", "3090"),
    (b"TN", "Minimum Tilt position is -907", "-907"),
    (b"TX", "Maximum Tilt position is 604", "604"),
    (b"PNU", "Minimum Pan user position is -3090", "-3090"),
    (b"PXU", "Maximum Pan user position is 3090", "3090"),
    (b"TNU", "Minimum Tilt user position is -907", "-907"),
    (b"TXU", "Maximum Tilt user position is 604", "604"),
    (b"PR", "185.1428 seconds arc per position", "185.1428"),
    (b"TR", "185.1428 seconds arc per position", "185.1428"),
]


@pytest.mark.parametrize(("cmd", "verbose", "terse"), QUERIES, ids=[q[0].decode() for q in QUERIES])
async def test_every_query_in_every_mode(
    port: RawPort, cmd: bytes, verbose: str, terse: str
) -> None:
    assert await port.ask(cmd + b" ") == cmd + b" * " + verbose.encode() + b"\r\n"
    assert await port.ask(cmd + b"\r") == cmd + b"\r* " + verbose.encode() + b"\r\n"
    await port.ask(b"FT ")
    assert await port.ask(cmd + b" ") == cmd + b" * " + terse.encode() + b"\r\n"
    await port.ask(b"ED ")
    assert await port.ask(cmd + b" ") == b"* " + terse.encode() + b"\r\n"
    await port.ask(b"FV ")
    assert await port.ask(cmd.lower() + b" ") == b"* " + verbose.encode() + b"\r\n"


async def test_settings_are_taken_and_reported(port: RawPort) -> None:
    await port.ask(b"FT ")
    for cmd, query, expected in [
        (b"PP1000 ", b"PP ", 1000),
        (b"TP-500 ", b"TP ", -500),
        (b"PO200 ", b"PP ", 1200),
        (b"TO-100 ", b"TP ", -600),
        (b"PS2500 ", b"PS ", 2500),
        (b"PD-500 ", b"PS ", 2000),  # a delta on the target speed
        (b"TA3000 ", b"TA ", 3000),
        (b"PB200 ", b"PB ", 200),
        (b"PU5000 ", b"PU ", 5000),
        (b"TL20 ", b"TL ", 20),
        (b"PNU-1000 ", b"PNU ", -1000),
        (b"TXU300 ", b"TXU ", 300),
    ]:
        assert await port.ask(cmd) == cmd + b"*\r\n"
        assert await value(port, query) == expected, cmd
    assert await value(port, b"PO ") == 1200  # the target, reached at once at time_scale 0


# -- refusals ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("cmd", "reply"),
    [
        (b"PP3091 ", b"PP3091 ! Maximum allowable Pan position is 3090\r\n"),
        (b"PP-3091 ", b"PP-3091 ! Minimum allowable Pan position is -3090\r\n"),
        (b"TP605 ", b"TP605 ! Maximum allowable Tilt position is 604\r\n"),
        (b"TP-908 ", b"TP-908 ! Minimum allowable Tilt position is -907\r\n"),
        (b"PO4000 ", b"PO4000 ! Maximum allowable Pan position is 3090\r\n"),
        (b"TO-2000 ", b"TO-2000 ! Minimum allowable Tilt position is -907\r\n"),
    ],
)
async def test_out_of_limit_targets_are_refused(port: RawPort, cmd: bytes, reply: bytes) -> None:
    assert await port.ask(cmd) == reply
    assert await port.ask(b"PO ") == b"PO * Target Pan position is 0\r\n"
    assert await port.ask(b"TO ") == b"TO * Target Tilt position is 0\r\n"


async def test_limits_at_the_edge_and_user_limits(port: RawPort) -> None:
    assert await port.ask(b"PP3090 ") == b"PP3090 *\r\n"
    assert await port.ask(b"TP-907 ") == b"TP-907 *\r\n"
    assert await port.ask(b"PXU1000 ") == b"PXU1000 *\r\n"
    assert await port.ask(b"PP1001 ") == b"PP1001 ! Maximum allowable Pan position is 1000\r\n"
    assert await port.ask(b"PXU4000 ") == b"PXU4000 ! Maximum allowable Pan position is 3090\r\n"
    assert await port.ask(b"TNU-100 ") == b"TNU-100 *\r\n"
    assert await port.ask(b"TP-101 ") == b"TP-101 ! Minimum allowable Tilt position is -100\r\n"
    assert await port.ask(b"PX ") == b"PX * Maximum Pan position is 3090\r\n"  # factory


async def test_limit_enforcement_can_be_lifted(port: RawPort) -> None:
    assert await port.ask(b"LD ") == b"LD *\r\n"
    assert await port.ask(b"L ") == (
        b"L * Limit bounds are DISABLED (hard limits only: use care)\r\n"
    )
    assert await port.ask(b"PP3100 ") == b"PP3100 *\r\n"
    assert await port.ask(b"PP ") == b"PP * Current Pan position is 3100\r\n"
    assert await port.ask(b"PP9000 ") == b"PP9000 *\r\n"
    assert await port.ask(b"PP ") == b"PP * Current Pan position is 3120\r\n"  # hard stop
    assert await port.ask(b"LE ") == b"LE *\r\n"
    assert await port.ask(b"PP3100 ") == b"PP3100 ! Maximum allowable Pan position is 3090\r\n"


@pytest.mark.parametrize(
    ("cmd", "reply"),
    [
        (b"PS6001 ", b"! Pan speed cannot exceed 6000 positions/sec"),
        (b"TS7000 ", b"! Tilt speed cannot exceed 6000 positions/sec"),
        (b"PS9 ", b"! Pan speed cannot be less than 10 positions/sec"),
        (b"PD5001 ", b"! Pan speed cannot exceed 6000 positions/sec"),
        (b"PB6001 ", b"! Pan speed cannot exceed 6000 positions/sec"),
        (b"PU10001 ", b"! Pan speed cannot exceed 10000 positions/sec"),
        (b"TU5 ", b"! Tilt speed cannot be less than 10 positions/sec"),
        (b"PL0 ", b"! Pan speed cannot be less than 1 positions/sec"),
        (b"PA0 ", b"! Illegal Command Argument"),
    ],
)
async def test_out_of_range_speeds_are_refused(port: RawPort, cmd: bytes, reply: bytes) -> None:
    assert await port.ask(cmd) == cmd + reply + b"\r\n"
    await port.ask(b"FT ")
    assert (
        await value(port, cmd[:2] + b" ")
        == {
            b"PS": 1000,
            b"TS": 1000,
            b"PD": 0,
            b"PB": 100,
            b"PU": 6000,
            b"TU": 6000,
            b"PL": 10,
            b"PA": 2000,
        }[cmd[:2]]
    )


async def test_lowered_upper_bound_applies(port: RawPort) -> None:
    assert await port.ask(b"PU3000 ") == b"PU3000 *\r\n"
    assert await port.ask(b"PS4000 ") == b"PS4000 ! Pan speed cannot exceed 3000 positions/sec\r\n"


@pytest.mark.parametrize(
    ("cmd", "reply"),
    [
        (b"XYZ ", b"XYZ ! Illegal Command\r\n"),
        (b"Q\r", b"Q\r! Illegal Command\r\n"),
        (b"PP12a ", b"PP12a ! Illegal Command Argument\r\n"),
        (b"PPx ", b"PPx ! Illegal Command Argument\r\n"),
        (b"PN5 ", b"PN5 ! Illegal Command Argument\r\n"),
        (b"PR1 ", b"PR1 ! Illegal Command Argument\r\n"),
        (b"V2 ", b"V2 ! Illegal Command Argument\r\n"),
    ],
)
async def test_illegal_commands(port: RawPort, cmd: bytes, reply: bytes) -> None:
    assert await port.ask(cmd) == reply
    await port.ask(b"ED ")
    assert await port.ask(cmd) == reply[len(cmd) :]


# -- motion -----------------------------------------------------------------------------------


async def test_moves_take_time_and_queries_report_the_moving_position(
    slow_emu: PtuEmulator, slow_port: RawPort
) -> None:
    port = slow_port
    await port.ask(b"FT ")
    await port.ask(b"ED ")
    t0 = time.monotonic()
    assert await port.ask(b"PP2000 ") == b"*\r\n"
    await asyncio.sleep(0.05)
    before = slow_emu.pan.position()
    mid = await value(port, b"PP ")
    after = slow_emu.pan.position()
    assert 0 < mid < 2000
    # The reply is the true position at some instant of the exchange: device time, which a
    # loaded machine cannot stretch the way it stretches the wall clock between two reads.
    assert math.floor(before) <= mid <= math.ceil(after)
    assert await value(port, b"PD ") > 0
    assert await value(port, b"PO ") == 2000
    assert await port.ask(b"A ") == b"*\r\n"
    elapsed = time.monotonic() - t0
    assert elapsed >= 0.9 * MOVE_2000_S * SLOW
    assert await value(port, b"PP ") == 2000
    assert await value(port, b"PD ") == 0


async def test_await_waits_for_both_axes(slow_emu: PtuEmulator, slow_port: RawPort) -> None:
    port = slow_port
    await port.ask(b"FT ")
    port.send(b"PP200 TP-900 A ")
    assert await port.line() == b"PP200 *\r\n"
    assert await port.line() == b"TP-900 *\r\n"
    assert await port.line() == b"A *\r\n"
    assert not slow_emu.pan.moving()
    assert not slow_emu.tilt.moving()
    assert await value(port, b"TP ") == -900


async def test_a_query_during_await_is_answered_after_it(slow_port: RawPort) -> None:
    port = slow_port
    await port.ask(b"FT ")
    port.send(b"PP2000 A PP ")
    assert await port.line() == b"PP2000 *\r\n"
    assert await port.line() == b"A *\r\n"
    assert await port.line() == b"PP * 2000\r\n"  # queued behind A: the move had ended


async def test_halt_stops_a_move_during_await(slow_emu: PtuEmulator, slow_port: RawPort) -> None:
    port = slow_port
    await port.ask(b"FT ")
    port.send(b"PP2000 A ")
    assert await port.line() == b"PP2000 *\r\n"
    await asyncio.sleep(0.04)
    port.send(b"H ")
    assert await port.line() == b"H *\r\n"  # a halt is executed at once, ahead of A
    assert await port.line() == b"A *\r\n"  # and ends the wait
    # Device time, not wall time: the head stands short of the target and stays there.
    stopped = await value(port, b"PP ")
    assert 0 < stopped < 2000
    await asyncio.sleep(0.05)
    assert await value(port, b"PP ") == stopped
    await asyncio.sleep(0.03)
    assert await value(port, b"PP ") == stopped
    assert await value(port, b"PD ") == 0
    assert not slow_emu.pan.moving()


async def test_halt_one_axis(slow_emu: PtuEmulator, slow_port: RawPort) -> None:
    port = slow_port
    await port.ask(b"FT ")
    port.send(b"PP2000 TP-900 ")
    await port.line()
    await port.line()
    await asyncio.sleep(0.02)
    assert await port.ask(b"HP ") == b"HP *\r\n"
    assert not slow_emu.pan.moving()
    assert slow_emu.tilt.moving()
    assert await port.ask(b"HT ") == b"HT *\r\n"
    assert not slow_emu.tilt.moving()
    assert -900 < await value(port, b"TP ") < 0


async def test_slaved_mode_waits_for_await(port: RawPort) -> None:
    await port.ask(b"FT ")
    assert await port.ask(b"S ") == b"S *\r\n"
    assert await port.ask(b"PP1000 ") == b"PP1000 *\r\n"
    assert await port.ask(b"TO-200 ") == b"TO-200 *\r\n"
    assert await value(port, b"PP ") == 0  # stored, not executed
    assert await value(port, b"PO ") == 1000
    assert await value(port, b"TO ") == -200
    assert await port.ask(b"A ") == b"A *\r\n"
    assert await value(port, b"PP ") == 1000
    assert await value(port, b"TP ") == -200
    assert await port.ask(b"PP0 ") == b"PP0 *\r\n"
    assert await port.ask(b"H ") == b"H *\r\n"  # a halt drops stored targets
    await port.ask(b"A ")
    assert await value(port, b"PP ") == 1000
    assert await port.ask(b"I ") == b"I *\r\n"
    await port.ask(b"PP0 ")
    assert await value(port, b"PP ") == 0


async def test_reset_recalibrates(tmp_path: Path) -> None:
    async with running_ptu(tmp_path / "ptu", time_scale=0.01, pan_zero_rad=0.02) as emu:
        port = await RawPort.open(emu.path)
        await port.ask(b"PP1000 ")
        emu.bump(1.0, -0.5)
        t0 = time.monotonic()
        assert await port.ask(b"R ", timeout=2.0) == b"R !T!T!P!P*\r\n"
        assert time.monotonic() - t0 > 0.05  # seeking the switches takes time
        assert await port.ask(b"PP ") == b"PP * Current Pan position is 0\r\n"
        assert await port.ask(b"TP ") == b"TP * Current Tilt position is 0\r\n"
        assert emu.pan_rad() == pytest.approx(0.02)  # the knock is undone
        assert emu.tilt_rad() == pytest.approx(0.0)
        await port.ask(b"ED ")
        assert await port.ask(b"R ", timeout=2.0) == b"!T!T!P!P*\r\n"
        await port.close()


async def test_control_modes(slow_emu: PtuEmulator, slow_port: RawPort) -> None:
    port = slow_port
    assert await port.ask(b"CV ") == b"CV *\r\n"
    assert await port.ask(b"C ") == b"C * Pure Velocity speed control mode\r\n"
    assert await port.ask(b"PS-500 ") == b"PS-500 *\r\n"
    await asyncio.sleep(0.03)
    await port.ask(b"FT ")
    assert await value(port, b"PP ") < 0
    assert await value(port, b"PD ") > 0
    assert await value(port, b"PS ") == -500
    assert await port.ask(b"PS7000 ") == b"PS7000 ! Pan speed cannot exceed 6000 positions/sec\r\n"
    assert await port.ask(b"PS0 ") == b"PS0 *\r\n"
    assert not slow_emu.pan.moving()
    assert await port.ask(b"CI ") == b"CI *\r\n"
    assert await port.ask(b"C ") == b"C * Independent speed control mode\r\n"
    assert await value(port, b"PS ") == 10  # PS0 left as a speed: raised to the lower bound


async def test_true_angles_for_the_world_model(tmp_path: Path) -> None:
    async with running_ptu(tmp_path / "ptu", pan_zero_rad=0.01, tilt_zero_rad=-0.02) as emu:
        assert emu.resolution_rad == pytest.approx(RES_RAD)
        port = await RawPort.open(emu.path)
        await port.ask(b"PP1000 ")
        await port.ask(b"TP-300 ")
        assert emu.pan.position() == 1000
        assert emu.pan_rad() == pytest.approx(1000 * RES_RAD + 0.01)
        assert emu.tilt_rad() == pytest.approx(-300 * RES_RAD - 0.02)
        emu.bump(1.0, -0.5)
        assert emu.pan_rad() == pytest.approx(1000 * RES_RAD + 0.01 + math.radians(1.0))
        assert emu.tilt_rad() == pytest.approx(-300 * RES_RAD - 0.02 - math.radians(0.5))
        # The unit does not notice the knock.
        assert await port.ask(b"PP ") == b"PP * Current Pan position is 1000\r\n"
        await port.close()


# -- fault switches -----------------------------------------------------------------------------


async def test_fault_no_answer_swallows_commands(emu: PtuEmulator, port: RawPort) -> None:
    emu.faults.set("no_answer", count=1)
    port.send(b"PP1000 ")
    assert await port.read_for(0.1) == b""
    assert await port.ask(b"PP ") == b"PP * Current Pan position is 0\r\n"  # not executed
    emu.faults.set("no_answer")
    port.send(b"V E ")
    assert await port.read_for(0.1) == b""
    emu.faults.clear()
    assert await port.ask(b"E ") == b"E * Echoing ON\r\n"


async def test_fault_garbage(emu: PtuEmulator, port: RawPort) -> None:
    emu.faults.set("garbage", count=1)
    port.send(b"PP1000 ")
    junk = await port.read_for(0.1)
    assert len(junk) == 7
    assert not junk.endswith(b"\r\n")
    assert set(junk) <= set(b"#%&?~\x00\x7f\xff\x13Qz")
    assert await port.ask(b"PP ") == b"PP * Current Pan position is 0\r\n"


async def test_fault_delay_holds_the_reply(emu: PtuEmulator, port: RawPort) -> None:
    emu.faults.set("delay", count=1, delay_s=0.2)
    t0 = time.monotonic()
    assert await port.ask(b"PP500 ") == b"PP500 *\r\n"
    assert time.monotonic() - t0 >= 0.19
    assert emu.faults.active is None  # the count is spent: the next reply is not held
    assert await port.ask(b"PP ") == b"PP * Current Pan position is 500\r\n"


async def test_fault_error_is_the_units_own(emu: PtuEmulator, port: RawPort) -> None:
    emu.faults.set("error", count=2)
    assert await port.ask(b"PP1000 ") == b"PP1000 ! Illegal Command\r\n"
    assert emu.pan.position() == 0  # not executed
    assert await port.ask(b"ED ") == b"ED ! Illegal Command\r\n"
    assert await port.ask(b"ED ") == b"ED *\r\n"
    emu.faults.set("error", count=1)
    assert await port.ask(b"PP ") == b"! Illegal Command\r\n"


async def test_fault_disconnect_with_a_count_comes_back_at_once(
    emu: PtuEmulator, port: RawPort
) -> None:
    await port.ask(b"FT ")
    await port.ask(b"PP700 ")
    emu.faults.set("disconnect", count=1)
    port.send(b"V ")
    with pytest.raises((serial.SerialException, OSError, asyncio.IncompleteReadError)):
        await port.line()
    await port.close()
    again = await RawPort.open(emu.path)  # the same path, a fresh pty
    assert await again.ask(b"PP ") == b"PP * 700\r\n"  # the unit kept its state and mode
    await again.close()


async def test_fault_disconnect_until_cleared(emu: PtuEmulator, port: RawPort) -> None:
    emu.faults.set("disconnect")
    port.send(b"V ")
    with pytest.raises((serial.SerialException, OSError, asyncio.IncompleteReadError)):
        await port.line()
    await port.close()
    seen = emu.commands_seen
    await asyncio.sleep(0.1)
    # Away: the path dangles. (Should another process have taken the pty number meanwhile,
    # since the link keeps its symlink, nothing is sent to what answers there.)
    try:
        stray = await RawPort.open(emu.path)
    except serial.SerialException:
        pass
    else:
        await stray.close()
    assert emu.commands_seen == seen
    emu.faults.clear()
    back: list[RawPort] = []

    async def reopen() -> bool:
        try:
            back.append(await RawPort.open(emu.path))
        except serial.SerialException:
            return False
        return True

    loop = asyncio.get_running_loop()
    end = loop.time() + 2.0
    while not await reopen():
        assert loop.time() < end, "the unit did not come back"
        await asyncio.sleep(0.02)
    assert await back[0].ask(b"E ") == b"E * Echoing ON\r\n"
    await back[0].close()


async def test_halt_is_immediate_only_for_halts(emu: PtuEmulator) -> None:
    assert emu.immediate(b"H ")
    assert emu.immediate(b"hp\r")
    assert emu.immediate(b"HT ")
    assert not emu.immediate(b"PP100 ")
    assert not emu.immediate(b"A ")
