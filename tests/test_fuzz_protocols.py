"""The byte protocols under random and near-valid input.

Drivers: whatever a unit sends back, parsing it raises only the drivers' own errors
(``ProtocolError`` for a reply that does not parse, ``DeviceReportedError`` for the unit's own
error reply, ``DeviceDisconnected`` only when the bytes ran out mid-reply), never anything
else. The replies go through the real ``SerialLine.transact`` over an in-memory stream.

Emulators: whatever a driver (or line noise) sends, an emulator answers or stays silent as
its unit would and never raises; their protocol modules raise only their own error types.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
from collections.abc import Iterator
from typing import Any

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from reliability_support import record

from server.devices.arm.movemaster.config import ArmConfig
from server.devices.arm.movemaster.driver import MovemasterArm
from server.devices.errors import (
    DeviceDisconnected,
    DeviceReportedError,
    ProtocolError,
)
from server.devices.ptu.dperception.config import PtuConfig
from server.devices.ptu.dperception.driver import PanTiltUnit
from server.devices.ptu.dperception.replies import classify
from server.devices.serial_line import SerialConfig
from server.devices.stand.isel.config import StandConfig
from server.devices.stand.isel.driver import IselStand
from server.sim.clock import SimClock
from server.sim.emulators import isel_protocol, movemaster_protocol, ptu_protocol
from server.sim.emulators.isel import IselEmulator
from server.sim.emulators.movemaster import MovemasterEmulator
from server.sim.emulators.ptu import PtuEmulator

pytestmark = pytest.mark.slow  # `make test-fast` leaves this file out

EXAMPLES = 300
FUZZ = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck))
COUNTS: dict[str, int] = {}


def _count(name: str) -> None:
    COUNTS[name] = COUNTS.get(name, 0) + 1


@pytest.fixture(scope="module")
def loop() -> Iterator[asyncio.AbstractEventLoop]:
    lp = asyncio.new_event_loop()
    yield lp
    lp.close()
    for name, n in sorted(COUNTS.items()):
        record("fuzz_protocols", {"target": name, "examples": n, "unexpected_exceptions": 0})


# -- driver side: a SerialLine reading canned bytes ----------------------------------------------


class _Writer:
    def __init__(self) -> None:
        self.written = bytearray()

    def write(self, data: bytes) -> None:
        self.written += data

    def is_closing(self) -> bool:
        return False

    def close(self) -> None:
        pass

    async def wait_closed(self) -> None:
        pass


def _feed(line: Any, data: bytes) -> asyncio.StreamReader:
    reader = asyncio.StreamReader()
    reader.feed_data(data)
    reader.feed_eof()
    line._reader, line._writer, line._dirty = reader, _Writer(), False
    return reader


def _fuzz_port() -> SerialConfig:
    return SerialConfig(port="fuzz://")


async def _parse(device: Any, data: bytes, call: Any) -> None:
    reader = _feed(device.line, data)
    try:
        await call()
    except (ProtocolError, DeviceReportedError):
        pass
    except DeviceDisconnected:
        assert reader.at_eof(), "a disconnect while bytes remained"


# Near-valid replies: pieces of the real grammar, shuffled and corrupted.
PTU_PIECES = st.sampled_from(
    [b"PP ", b"TP ", b"PD ", b"PP1000 ", b"* ", b"*", b"! ", b"!", b"!T!T!P!P*", b"1000",
     b"-907", b"Current Pan position is 1000", b"Illegal Command", b"\r\n", b"\r", b"\n",
     b" ", b"\x00", b"\xff", b"+", b"-", b"1e9", b"99999999999999999999", b".", b"E ",
     b"* Echoing ON", b"185.1428 seconds arc per position"]
)  # fmt: skip
ISEL_PIECES = st.sampled_from(
    [b"0", b"1", b"2", b"5", b"9", b"D", b"F", b"R", b"000000", b"FFFFFF", b"800000",
     b"7FFFFF", b"0A0B0C", b"G", b"\x00", b"\xfd", b"\r", b"zz"]
)  # fmt: skip
ARM_PIECES = st.sampled_from(
    [b"0", b"1", b"2", b"9", b"+250.0", b"-0.0", b"+.5", b"1.", b",", b",,", b" ", b"\r\n",
     b"\r", b"\n", b"nan", b"inf", b"1e400", b"+-1", b"\x00", b"\xff", b"E", b"\t",
     b"99999999999999999999999999.9"]
)  # fmt: skip


def _replies(pieces: st.SearchStrategy[bytes]) -> st.SearchStrategy[bytes]:
    near = st.lists(pieces, max_size=12).map(b"".join)
    return st.one_of(st.binary(max_size=300), near, near.map(lambda b: b + b"\r\n"))


@FUZZ
@given(
    sent=st.sampled_from(["PP ", "TP ", "PD ", "E ", "PP1000 ", "H "]),
    line=st.text(max_size=80),
    query=st.booleans(),
)
def test_ptu_reply_classification_raises_only_protocol_errors(sent, line, query) -> None:
    _count("ptu replies.classify")
    try:
        reply = classify(sent, line, query)
    except ProtocolError:
        return
    if reply is not None:
        try:
            value = reply.number()
        except ProtocolError:
            return
        assert math.isfinite(value) or not reply.ok


@FUZZ
@given(data=_replies(PTU_PIECES), query=st.booleans(), echo=st.booleans())
def test_ptu_driver_parses_any_reply_into_its_own_errors(loop, data, query, echo) -> None:
    _count("ptu driver _tx/_query")
    ptu = PanTiltUnit("ptu_fuzz", PtuConfig(serial=_fuzz_port()))
    if echo:
        data = b"PP " + data
    call = (lambda: ptu._query("PP")) if query else (lambda: ptu._tx("PP1000"))
    loop.run_until_complete(_parse(ptu, data, call))


@FUZZ
@given(data=_replies(ISEL_PIECES), position=st.booleans())
def test_isel_driver_parses_any_reply_into_its_own_errors(loop, data, position) -> None:
    _count("isel driver replies")
    stand = IselStand("stand_fuzz", StandConfig(serial=_fuzz_port()))
    call = stand._read_position if position else (lambda: stand._command("@07", 1.0))
    loop.run_until_complete(_parse(stand, data, call))


@FUZZ
@given(data=_replies(ARM_PIECES), where=st.booleans())
@example(data=b"1" + b"0" * 400 + b",0,0,0,0\r\n", where=True)  # a float that overflows
def test_arm_driver_parses_any_reply_into_its_own_errors(loop, data, where) -> None:
    _count("arm driver WH/ER")
    arm = MovemasterArm("arm_fuzz", ArmConfig(serial=_fuzz_port()))
    call = arm._where if where else (lambda: arm._check_error(1.0, "ER"))
    loop.run_until_complete(_parse(arm, data, call))
    if arm._pose is not None:  # a pose taken from the reply is a real one
        assert all(math.isfinite(v) for v in arm._pose), arm._pose


# -- emulator side ---------------------------------------------------------------------------------

PTU_COMMANDS = st.sampled_from(
    [b"PP", b"TP", b"PO", b"TO", b"PS", b"TS", b"PA", b"PU", b"PL", b"PB", b"PN", b"PX",
     b"PNU", b"TXU", b"PD", b"TD", b"PR", b"A", b"I", b"S", b"H", b"HP", b"R", b"L", b"LE",
     b"LD", b"C", b"CI", b"CV", b"V", b"E", b"EE", b"ED", b"F", b"FT", b"FV", b"pp", b"Q",
     b"1000", b"-3091", b"+", b"-", b"x", b"\xff", b"\xb2", b" ", b"\r", b"\n"]
)  # fmt: skip
NUMBERS = st.sampled_from(
    [b"0", b"7", b"-1", b"+30", b"100", b"10000", b"99999999", b"", b" ", b"x", b"\xb2",
     b"\xb9", b"\xbd", b"1.5", b"-", b"0x10"]
)  # fmt: skip
ISEL_COMMANDS = st.tuples(
    st.sampled_from([b"@0", b"@1", b"@", b"@\xb2", b"", b"0", b"\xfd"]),
    st.sampled_from([b"", b"7", b"3", b"R", b"A", b"M", b"P", b"d", b"n", b"\xb2", b"X", b"a"]),
    st.lists(NUMBERS, max_size=9).map(b",".join),
).map(b"".join)
ARM_COMMANDS = st.sampled_from(
    [b"NT", b"SP", b"MP", b"DW", b"MJ", b"WH", b"GO", b"GC", b"GW", b"RS", b"ER", b"HL",
     b"mp", b"XX", b" ", b"250", b"0", b"-9999.9", b"1e5", b"nan", b"inf", b"1_0", b",",
     b".5", b"\r", b"\n", b"\xff"]
)  # fmt: skip


def _commands(pieces: st.SearchStrategy[bytes]) -> st.SearchStrategy[bytes]:
    """Random bytes, or commands made of the grammar's pieces (each command a few pieces and
    an end), several to a buffer."""
    ends = st.sampled_from([b"\r", b" ", b"\n", b"\r\n", b""])
    command = st.tuples(st.lists(pieces, min_size=1, max_size=5).map(b"".join), ends)
    near = st.lists(command.map(b"".join), min_size=1, max_size=8).map(b"".join)
    return st.one_of(st.binary(max_size=200), near)


def _drive(loop: asyncio.AbstractEventLoop, emu: Any, data: bytes) -> list[bytes]:
    """What ``emu`` answers to ``data``, as its reader and executor would run it."""

    async def run() -> list[bytes]:
        replies = []
        buf = bytearray(data)
        for raw in emu.split(buf):
            emu.immediate(raw)
            emu.error_reply(raw)
            reply = await emu.handle(raw)
            if reply:
                replies.append(reply)
        return replies

    return loop.run_until_complete(run())


@pytest.fixture(scope="module")
def emulators() -> dict[str, Any]:
    clock = SimClock(0.0)
    return {"ptu": PtuEmulator(clock), "isel": IselEmulator(clock),
            "movemaster": MovemasterEmulator(clock)}  # fmt: skip


@FUZZ
@given(data=_commands(PTU_COMMANDS))
def test_the_ptu_emulator_answers_anything_without_raising(loop, emulators, data) -> None:
    _count("ptu emulator")
    for reply in _drive(loop, emulators["ptu"], data):
        assert reply.endswith(b"\r\n")
        assert b"*" in reply or b"!" in reply, reply


@FUZZ
@given(data=_commands(ISEL_COMMANDS))
def test_the_isel_emulator_answers_anything_without_raising(loop, emulators, data) -> None:
    _count("isel emulator")
    codes = {c.value for c in isel_protocol.ErrorCode}
    for reply in _drive(loop, emulators["isel"], data):
        assert reply in codes or (len(reply) == 19 and reply[:1] == b"0"), reply


@FUZZ
@given(data=_commands(ARM_COMMANDS))
def test_the_movemaster_emulator_answers_anything_without_raising(loop, emulators, data) -> None:
    _count("movemaster emulator")
    emu = emulators["movemaster"]
    for reply in _drive(loop, emu, data):
        assert reply.endswith(b"\r\n")
    emu.error_state = 0  # keep it taking motion commands


@FUZZ
@given(data=st.one_of(st.binary(max_size=200), _commands(PTU_COMMANDS), _commands(ISEL_COMMANDS),
                      _commands(ARM_COMMANDS)))  # fmt: skip
@example(data=b"@0\xb2\r")  # "²".isdigit(), and int("²") raised ValueError
def test_the_protocol_parsers_raise_only_their_own_errors(data) -> None:
    _count("emulator protocol parsers")
    for raw in ptu_protocol.split_commands(bytearray(data)):
        cmd = ptu_protocol.parse(raw)  # never raises: an unknown command is a Command too
        if cmd.arg is not None:
            ptu_protocol.parse_int(cmd.arg)
    for line in data.split(b"\r"):
        with contextlib.suppress(isel_protocol.IselError):
            isel_protocol.parse(line + b"\r")
    for raw in movemaster_protocol.split_commands(bytearray(data)):
        movemaster_protocol.mnemonic(raw)
        with contextlib.suppress(movemaster_protocol.CommandError):
            movemaster_protocol.parse(raw)
