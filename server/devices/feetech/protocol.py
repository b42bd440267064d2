"""The Feetech STS/SMS packet, as the vendor's SDK (``scservo_sdk``) writes and reads it.

An instruction packet is ``FF FF id len instr params... chk`` and a status packet (the
servo's reply) ``FF FF id len error params... chk``, where ``len`` counts the bytes after
itself (instruction or error, parameters, checksum) and the checksum is the inverted low
byte of the sum of everything between the header and the checksum. Multi-byte registers
are little-endian on the STS series (the SCS series is big-endian and is not handled here).
"""

from __future__ import annotations

import asyncio
import enum
from dataclasses import dataclass

from server.devices.errors import DeviceDisconnected, ProtocolError

HEADER = b"\xff\xff"
BROADCAST_ID = 0xFE
MAX_ID = 0xFD
"""The highest id a servo can answer with (0xFE is broadcast; the SDK refuses more)."""
MAX_PARAMS = 250 - 6
"""The SDK's packet ceiling (250 bytes) less the framing."""


class Instruction(enum.IntEnum):
    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    SYNC_READ = 0x82
    SYNC_WRITE = 0x83


class ErrorBit(enum.IntFlag):
    """The status packet's error byte. The SDK names bits 0-3 and 5; bit 4 is the angle
    limit in Feetech's status register (address 65)."""

    VOLTAGE = 0x01
    ANGLE_SENSOR = 0x02
    OVERHEAT = 0x04
    OVERCURRENT = 0x08
    ANGLE_LIMIT = 0x10
    OVERLOAD = 0x20


def describe_error(error: int) -> str:
    """``overheat, overload`` for the bits set in ``error`` (unknown bits by number)."""
    names = [b.name.lower() for b in ErrorBit if b.name is not None and error & b]
    names += [f"bit {i}" for i in range(6, 8) if error >> i & 1]
    return ", ".join(names) or "none"


def checksum(body: bytes) -> int:
    """Inverted sum of id, length, instruction (or error) and parameters."""
    return ~sum(body) & 0xFF


def _check_id(servo_id: int, *, broadcast: bool) -> None:
    top = BROADCAST_ID if broadcast else MAX_ID
    if not 0 <= servo_id <= top:
        raise ValueError(f"servo id {servo_id} outside 0..{top}")


def encode_instruction(servo_id: int, instruction: int, params: bytes = b"") -> bytes:
    """One instruction packet. Raises ValueError for an id or a length the bus cannot carry."""
    _check_id(servo_id, broadcast=True)
    if not 0 <= instruction <= 0xFF:
        raise ValueError(f"instruction {instruction} is not a byte")
    if len(params) > MAX_PARAMS:
        raise ValueError(f"{len(params)} parameter bytes; a packet holds at most {MAX_PARAMS}")
    body = bytes((servo_id, len(params) + 2, instruction)) + bytes(params)
    return HEADER + body + bytes((checksum(body),))


@dataclass(frozen=True)
class Status:
    """A servo's reply: who answered, its error byte and the data read (if any)."""

    servo_id: int
    error: int
    params: bytes = b""

    def encode(self) -> bytes:
        """The packet a servo would send (the emulator frames its own; tests use this)."""
        _check_id(self.servo_id, broadcast=False)
        body = bytes((self.servo_id, len(self.params) + 2, self.error)) + self.params
        return HEADER + body + bytes((checksum(body),))


def decode_status(frame: bytes) -> Status:
    """Parse exactly one status packet, or raise ProtocolError saying what is wrong."""
    if len(frame) < 6:
        raise ProtocolError(f"status packet too short ({len(frame)} bytes): {frame.hex(' ')}")
    if frame[:2] != HEADER:
        raise ProtocolError(f"status packet does not start with FF FF: {frame.hex(' ')}")
    servo_id, length = frame[2], frame[3]
    if servo_id > MAX_ID:
        raise ProtocolError(f"status packet from invalid id {servo_id:#04x}")
    if length < 2 or len(frame) != length + 4:
        raise ProtocolError(
            f"status packet length byte {length} does not match its {len(frame)} bytes"
        )
    want = checksum(frame[2:-1])
    if frame[-1] != want:
        raise ProtocolError(
            f"wrong checksum from servo {servo_id}: got {frame[-1]:#04x}, want {want:#04x}"
        )
    return Status(servo_id, frame[4], bytes(frame[5:-1]))


async def read_status(reader: asyncio.StreamReader) -> Status:
    """Read one status packet from the stream: the header and length first, then the rest.

    Strict: a reply that does not begin with ``FF FF`` is refused rather than scanned for a
    header, since on a shared bus bytes before it mean another servo's reply was cut short."""
    try:
        head = await reader.readexactly(4)
        if head[:2] != HEADER:
            raise ProtocolError(f"reply does not start with FF FF: {head.hex(' ')}")
        if head[3] < 2:
            raise ProtocolError(f"reply length byte {head[3]} is below the minimum of 2")
        rest = await reader.readexactly(head[3])
    except asyncio.IncompleteReadError as e:
        raise DeviceDisconnected("connection closed in the middle of a reply") from e
    return decode_status(head + rest)
