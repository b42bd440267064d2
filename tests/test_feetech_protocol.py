"""The Feetech packet and control table, against the vendor SDK's own bytes and constants.

The SDK (``scservo_sdk``) builds its packets on a port handler; a recording one here
captures what it would have written, so our encoder is compared with the SDK's byte for
byte, and the SDK's own reader judges our status packets.
"""

from __future__ import annotations

import asyncio
import importlib
from typing import Any

import pytest
import scservo_sdk as scs
from hypothesis import given, settings
from hypothesis import strategies as st

from server.devices.errors import DeviceDisconnected, ProtocolError
from server.devices.feetech.control_table import STS3215, register
from server.devices.feetech.protocol import (
    BROADCAST_ID,
    MAX_ID,
    ErrorBit,
    Instruction,
    Status,
    checksum,
    decode_status,
    describe_error,
    encode_instruction,
    read_status,
)

FAST = settings(max_examples=200, deadline=None)
ids = st.integers(0, MAX_ID)
addresses = st.integers(0, 0xFF)
payloads = st.binary(min_size=1, max_size=32)


class RecordingPort:
    """Stands in for ``scservo_sdk.PortHandler``: records writes, replays ``rx``."""

    def __init__(self, rx: bytes = b"") -> None:
        self.is_using = False
        self.written: list[bytes] = []
        self._rx = bytearray(rx)

    def clearPort(self) -> None:  # the SDK's names
        pass

    def writePort(self, packet: list[int]) -> int:
        self.written.append(bytes(packet))
        return len(packet)

    def readPort(self, length: int) -> bytes:
        out = bytes(self._rx[:length])
        del self._rx[:length]
        return out

    def setPacketTimeout(self, *_: Any) -> None:
        pass

    def isPacketTimeout(self) -> bool:
        return True  # nothing more will come


def sdk(rx: bytes = b"") -> tuple[Any, RecordingPort]:
    port = RecordingPort(rx)
    return scs.sms_sts(port), port


# -- the instruction packet -------------------------------------------------------------


def test_ping_packet_is_the_documented_bytes() -> None:
    # Feetech's manual: ping id 1 is FF FF 01 02 01 FB.
    assert encode_instruction(1, Instruction.PING) == bytes.fromhex("ff ff 01 02 01 fb")


@FAST
@given(ids)
def test_ping_matches_the_sdk(servo_id: int) -> None:
    ph, port = sdk()
    ph.ping(servo_id)
    assert port.written[0] == encode_instruction(servo_id, Instruction.PING)


@FAST
@given(ids, addresses, st.integers(1, 0xFF))
def test_read_matches_the_sdk(servo_id: int, address: int, length: int) -> None:
    ph, port = sdk()
    ph.readTx(servo_id, address, length)
    assert port.written == [
        encode_instruction(servo_id, Instruction.READ, bytes((address, length)))
    ]


@FAST
@given(st.integers(0, BROADCAST_ID), addresses, payloads)
def test_write_and_reg_write_match_the_sdk(servo_id: int, address: int, data: bytes) -> None:
    ph, port = sdk()
    ph.writeTxOnly(servo_id, address, len(data), list(data))
    ph.regWriteTxOnly(servo_id, address, len(data), list(data))
    params = bytes((address,)) + data
    assert port.written == [
        encode_instruction(servo_id, Instruction.WRITE, params),
        encode_instruction(servo_id, Instruction.REG_WRITE, params),
    ]


@FAST
@given(addresses, st.integers(1, 8), st.lists(ids, min_size=1, max_size=12, unique=True))
def test_sync_read_and_write_match_the_sdk(address: int, length: int, servo_ids: list[int]):
    ph, port = sdk()
    ph.syncReadTx(address, length, servo_ids, len(servo_ids))
    port.is_using = False  # the SDK frees the port only once the replies are read
    write_params = [b for i in servo_ids for b in (i, *([0x5A] * length))]
    ph.syncWriteTxOnly(address, length, write_params, len(write_params))
    head = bytes((address, length))
    assert port.written == [
        encode_instruction(BROADCAST_ID, Instruction.SYNC_READ, head + bytes(servo_ids)),
        encode_instruction(BROADCAST_ID, Instruction.SYNC_WRITE, head + bytes(write_params)),
    ]


def test_encoder_refuses_what_the_bus_cannot_carry() -> None:
    with pytest.raises(ValueError, match="servo id 255"):
        encode_instruction(0xFF, Instruction.PING)
    with pytest.raises(ValueError, match="at most"):
        encode_instruction(1, Instruction.WRITE, bytes(245))


# -- the status packet ------------------------------------------------------------------

statuses = st.builds(Status, ids, st.integers(0, 0x7F), st.binary(max_size=64))


@FAST
@given(statuses)
def test_status_round_trip(status: Status) -> None:
    assert decode_status(status.encode()) == status


@FAST
@given(statuses)
def test_the_sdk_reads_our_status_packets(status: Status) -> None:
    ph, _ = sdk(rx=status.encode())
    rx, result = ph.rxPacket()
    assert result == scs.COMM_SUCCESS
    assert (rx[2], rx[4], bytes(rx[5:-1])) == (status.servo_id, status.error, status.params)


@FAST
@given(statuses, st.data())
def test_any_single_bit_flip_is_refused(status: Status, data: st.DataObject) -> None:
    frame = bytearray(status.encode())
    bit = data.draw(st.integers(0, 8 * len(frame) - 1))
    frame[bit // 8] ^= 1 << (bit % 8)
    with pytest.raises(ProtocolError):
        decode_status(bytes(frame))


def test_wrong_checksum_says_so() -> None:
    frame = bytearray(Status(3, 0, b"\x00\x08").encode())
    frame[-1] ^= 0xFF
    with pytest.raises(ProtocolError, match="wrong checksum from servo 3"):
        decode_status(bytes(frame))


@FAST
@given(st.binary(max_size=80))
def test_decoder_against_garbage(junk: bytes) -> None:
    try:
        status = decode_status(junk)
    except ProtocolError:
        return
    assert status.encode() == junk  # only a well-formed packet gets through


async def _read_from(data: bytes) -> Status:
    reader = asyncio.StreamReader()
    reader.feed_data(data)
    reader.feed_eof()
    return await read_status(reader)


@FAST
@given(st.binary(max_size=80))
def test_stream_reader_against_garbage(junk: bytes) -> None:
    try:
        status = asyncio.run(_read_from(junk))
    except (ProtocolError, DeviceDisconnected):
        return
    assert junk.startswith(status.encode())


def test_truncated_reply_is_a_disconnect_not_a_hang() -> None:
    with pytest.raises(DeviceDisconnected, match="middle of a reply"):
        asyncio.run(_read_from(Status(1, 0, b"\x01\x02").encode()[:-1]))


def test_checksum_and_error_names() -> None:
    assert checksum(bytes((1, 2, 1))) == 0xFB
    assert describe_error(ErrorBit.OVERHEAT | ErrorBit.OVERLOAD) == "overheat, overload"
    assert describe_error(0x80) == "bit 7"
    # The SDK's own bit values (its package re-exports a class of the module's name).
    pph = importlib.import_module("scservo_sdk.protocol_packet_handler")
    assert ErrorBit.VOLTAGE == pph.ERRBIT_VOLTAGE
    assert ErrorBit.ANGLE_SENSOR == pph.ERRBIT_ANGLE
    assert ErrorBit.OVERHEAT == pph.ERRBIT_OVERHEAT
    assert ErrorBit.OVERCURRENT == pph.ERRBIT_OVERELE
    assert ErrorBit.OVERLOAD == pph.ERRBIT_OVERLOAD


# -- the control table ------------------------------------------------------------------

SDK_NAMES = {
    "model": "MODEL_L",
    "id": "ID",
    "baud_rate": "BAUD_RATE",
    "min_angle_limit": "MIN_ANGLE_LIMIT_L",
    "max_angle_limit": "MAX_ANGLE_LIMIT_L",
    "homing_offset": "OFS_L",
    "mode": "MODE",
    "torque_enable": "TORQUE_ENABLE",
    "acceleration": "ACC",
    "goal_position": "GOAL_POSITION_L",
    "goal_time": "GOAL_TIME_L",
    "goal_speed": "GOAL_SPEED_L",
    "lock": "LOCK",
    "present_position": "PRESENT_POSITION_L",
    "present_speed": "PRESENT_SPEED_L",
    "present_load": "PRESENT_LOAD_L",
    "present_voltage": "PRESENT_VOLTAGE",
    "present_temperature": "PRESENT_TEMPERATURE",
    "moving": "MOVING",
    "present_current": "PRESENT_CURRENT_L",
}


@pytest.mark.parametrize("name", sorted(SDK_NAMES))
def test_addresses_are_the_sdks(name: str) -> None:
    sdk_name = SDK_NAMES[name]
    assert STS3215[name].address == getattr(scs, f"SMS_STS_{sdk_name}")
    if sdk_name.endswith("_L"):
        assert STS3215[name].size == 2
        assert getattr(scs, f"SMS_STS_{sdk_name[:-2]}_H") == STS3215[name].address + 1


@FAST
@given(st.integers(-32767, 32767))
def test_sign_magnitude_is_the_sdks(value: int) -> None:
    reg = STS3215["goal_speed"]
    ph, _ = sdk()
    raw = int.from_bytes(reg.encode(value), "little")
    assert raw == ph.scs_toscs(value, 15)
    assert reg.decode(reg.encode(value)) == ph.scs_tohost(raw, 15) == value


@FAST
@given(st.sampled_from(sorted(STS3215)), st.data())
def test_every_register_round_trips(name: str, data: st.DataObject) -> None:
    reg = STS3215[name]
    if reg.sign_bit is None:
        value = data.draw(st.integers(0, (1 << (8 * reg.size)) - 1))
    else:
        top = (1 << reg.sign_bit) - 1
        value = data.draw(st.integers(-top, top))
    assert reg.decode(reg.encode(value)) == value


def test_register_errors_are_clear() -> None:
    with pytest.raises(ValueError, match="does not fit"):
        STS3215["goal_position"].encode(40000)
    with pytest.raises(ValueError, match="does not fit"):
        STS3215["torque_enable"].encode(256)
    with pytest.raises(KeyError, match="no STS3215 register 'goal'"):
        register("goal")
    assert STS3215["id"].eeprom and not STS3215["torque_enable"].eeprom
