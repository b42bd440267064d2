"""The STS3215 control table: the registers a driver reads and writes.

Addresses and sizes are the vendor SDK's (``scservo_sdk/sms_sts.py``: ``SMS_STS_*``), the
rest (limits, torque limit, status) as lerobot's ``STS_SMS_SERIES_CONTROL_TABLE`` lists
them. Below address 40 the table is EEPROM (kept over power-off while ``lock`` is 1), from
40 RAM. Words are little-endian; signed quantities are sign-magnitude with the sign in
``sign_bit`` (15 for positions and speeds, 10 for the load, 11 for the homing offset).
"""

from __future__ import annotations

from dataclasses import dataclass

MODEL_STS3215 = 777
"""What address 3 holds on an STS3215 (``ping`` in the SDK reads it)."""
EEPROM_END = 40
BAUD_CODES = {
    1_000_000: 0,
    500_000: 1,
    250_000: 2,
    128_000: 3,
    115_200: 4,
    76_800: 5,
    57_600: 6,
    38_400: 7,
}
"""Baud-rate register values (``SMS_STS_1M`` ... in the SDK)."""


@dataclass(frozen=True)
class Register:
    name: str
    address: int
    size: int
    writable: bool = True
    sign_bit: int | None = None
    moves: bool = False
    """Writing it can set the servo in motion: such writes take the device's gate."""

    @property
    def eeprom(self) -> bool:
        return self.address < EEPROM_END

    def encode(self, value: int) -> bytes:
        """The register's bytes for ``value``; ValueError when it does not fit."""
        if self.sign_bit is not None:
            magnitude = abs(value)
            if magnitude >= 1 << self.sign_bit:
                raise ValueError(f"{self.name}: |{value}| does not fit below bit {self.sign_bit}")
            raw = magnitude | (1 << self.sign_bit) if value < 0 else magnitude
        else:
            if not 0 <= value < 1 << (8 * self.size):
                raise ValueError(f"{self.name}: {value} does not fit in {self.size} byte(s)")
            raw = value
        return raw.to_bytes(self.size, "little")

    def decode(self, data: bytes) -> int:
        if len(data) != self.size:
            raise ValueError(f"{self.name}: {len(data)} bytes, want {self.size}")
        raw = int.from_bytes(data, "little")
        if self.sign_bit is None:
            return raw
        magnitude = raw & ((1 << self.sign_bit) - 1)
        return -magnitude if raw >> self.sign_bit & 1 else magnitude


_REGISTERS = (
    Register("firmware_major", 0, 1, writable=False),
    Register("firmware_minor", 1, 1, writable=False),
    Register("model", 3, 2, writable=False),
    Register("id", 5, 1),
    Register("baud_rate", 6, 1),
    Register("return_delay", 7, 1),
    Register("status_level", 8, 1),
    Register("min_angle_limit", 9, 2),
    Register("max_angle_limit", 11, 2),
    Register("max_temperature", 13, 1),
    Register("max_voltage", 14, 1),
    Register("min_voltage", 15, 1),
    Register("max_torque", 16, 2),
    Register("p_coefficient", 21, 1),
    Register("d_coefficient", 22, 1),
    Register("i_coefficient", 23, 1),
    Register("homing_offset", 31, 2, sign_bit=11),
    Register("mode", 33, 1),
    Register("torque_enable", 40, 1, moves=True),
    Register("acceleration", 41, 1),
    Register("goal_position", 42, 2, sign_bit=15, moves=True),
    Register("goal_time", 44, 2, moves=True),
    Register("goal_speed", 46, 2, sign_bit=15, moves=True),
    Register("torque_limit", 48, 2),
    Register("lock", 55, 1),
    Register("present_position", 56, 2, writable=False, sign_bit=15),
    Register("present_speed", 58, 2, writable=False, sign_bit=15),
    Register("present_load", 60, 2, writable=False, sign_bit=10),
    Register("present_voltage", 62, 1, writable=False),
    Register("present_temperature", 63, 1, writable=False),
    Register("status", 65, 1, writable=False),
    Register("moving", 66, 1, writable=False),
    Register("present_current", 69, 2, writable=False, sign_bit=15),
)

STS3215: dict[str, Register] = {r.name: r for r in _REGISTERS}


def register(name_or_register: str | Register) -> Register:
    """The STS3215 register of that name (or the register itself); KeyError names the
    known ones."""
    if isinstance(name_or_register, Register):
        return name_or_register
    try:
        return STS3215[name_or_register]
    except KeyError:
        known = ", ".join(STS3215)
        raise KeyError(f"no STS3215 register {name_or_register!r}; known: {known}") from None
