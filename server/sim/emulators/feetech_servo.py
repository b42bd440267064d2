"""One simulated STS3215 servo: its control table and its motion in device time.

Behaviour the vendor documents loosely, as chosen here:

- the table is 256 bytes, factory defaults below; addresses are the SDK's (``sms_sts.py``);
- position mode only (``mode`` 0); the goal is held within the angle limits (9, 11) and,
  with both limits 0 (multi-turn on the real servo), within 0..4095;
- motion starts when a goal, speed or acceleration is written with torque on, or when torque
  is switched on (toward the goal register, as the real servo does: drivers write the
  present position to the goal first); trapezoidal at ``goal_speed`` steps/s (0: the
  servo's top speed) and ``acceleration`` x 100 steps/s^2 (0: no ramp); ``goal_time`` is
  stored but not modelled; torque off stops the servo where it is;
- read-only registers (model, present values, moving) ignore writes; EEPROM writes take
  effect at once whatever ``lock`` says (persistence over power-off is not modelled);
- ``alarm`` holds error bits reported in every status packet (a hot or overloaded servo);
- the load is 0 (nothing pulls on a simulated horn), voltage 12.0 V, temperature 30 °C.

Its horn is a joint of the world's backend (``backend.joint``, in counts): on a rig the
world moves what the servo turns; alone, a kinematic backend of its own.
"""

from __future__ import annotations

from collections.abc import Callable

from server.sim.backend import Backend
from server.sim.motion import Axis, Move

MODEL = 777
TOP_SPEED = 3400.0  # steps/s at goal speed 0 (about 50 rpm, the STS3215's no-load speed)
ACCEL_UNIT = 100.0  # steps/s^2 per unit of the acceleration register
STEPS = 4096

ADDR_ID = 5
ADDR_MIN_LIMIT = 9
ADDR_MAX_LIMIT = 11
ADDR_TORQUE = 40
ADDR_ACCEL = 41
ADDR_GOAL = 42
ADDR_GOAL_SPEED = 46
ADDR_PRESENT = 56
ADDR_MOVING = 66
_READ_ONLY = {0, 1, 2, 3, 4, *range(56, 72)}
_DEFAULTS = {
    0: 3,  # firmware 3.10
    1: 10,
    3: MODEL & 0xFF,
    4: MODEL >> 8,
    6: 0,  # 1 Mbaud
    7: 0,  # return delay
    8: 1,  # answer every instruction
    11: 4095 & 0xFF,
    12: 4095 >> 8,
    13: 70,  # max temperature °C
    14: 140,  # max voltage, 0.1 V
    15: 40,  # min voltage
    16: 1000 & 0xFF,  # max torque, 0.1 %
    17: 1000 >> 8,
    21: 32,  # P
    22: 32,  # D
    48: 1000 & 0xFF,  # torque limit
    49: 1000 >> 8,
    62: 120,  # 12.0 V
    63: 30,  # °C
}


def _word(table: bytearray, address: int) -> int:
    return table[address] | table[address + 1] << 8


def _sign_magnitude(value: int, bit: int = 15) -> int:
    magnitude = min(abs(value), (1 << bit) - 1)
    return magnitude | (1 << bit) if value < 0 else magnitude


class Servo:
    def __init__(
        self, servo_id: int, backend: Backend, position: int = 2048, joint: str | None = None
    ) -> None:
        self.backend = backend
        self.table = bytearray(256)
        for address, value in _DEFAULTS.items():
            self.table[address] = value
        self.table[ADDR_ID] = servo_id
        self.table[ADDR_GOAL : ADDR_GOAL + 2] = position.to_bytes(2, "little")
        self.axis: Axis = backend.joint(joint or f"servo{servo_id}", float(position))
        self._to_axis: Callable[[float], float] = float
        self._to_counts: Callable[[float], float] = float
        self.alarm: int = 0
        """Error bits reported in every status packet, set by tests."""
        self.staged: tuple[int, bytes] | None = None
        """A REG WRITE waiting for ACTION."""

    def set_transmission(
        self, to_axis: Callable[[float], float], to_counts: Callable[[float], float]
    ) -> None:
        """What the horn drives, in the world's units (linear: a jaw's opening in mm); the
        joint keeps the servo's present count."""
        here = self.position()
        self._to_axis, self._to_counts = to_axis, to_counts
        self.axis.set_position(to_axis(here))

    def _per_count(self) -> float:
        return abs(self._to_axis(1.0) - self._to_axis(0.0))

    @property
    def servo_id(self) -> int:
        return self.table[ADDR_ID]

    @property
    def torque(self) -> bool:
        return bool(self.table[ADDR_TORQUE])

    # -- motion --------------------------------------------------------------------------

    def position(self) -> float:
        return self._to_counts(self.axis.position())

    def speed(self) -> float:
        """Steps/s now, by a central difference of the planned profile."""
        return self.axis.velocity() / self._per_count() if self.axis.moving() else 0.0

    def moving(self) -> bool:
        return self.axis.moving()

    def _limits(self) -> tuple[int, int]:
        low, high = _word(self.table, ADDR_MIN_LIMIT), _word(self.table, ADDR_MAX_LIMIT)
        if low == high == 0:
            return 0, STEPS - 1
        return low, high

    def _start(self) -> None:
        move = self.planned()
        self.backend.move([move])

    def planned(self) -> Move:
        """The move the registers ask for now (the emulator starts a sync write's together)."""
        raw = _word(self.table, ADDR_GOAL)
        goal = -(raw & 0x7FFF) if raw & 0x8000 else raw
        low, high = self._limits()
        goal = min(max(goal, low), high)
        speed_raw = _word(self.table, ADDR_GOAL_SPEED) & 0x7FFF
        speed = float(speed_raw) if speed_raw else TOP_SPEED
        accel = self.table[ADDR_ACCEL] * ACCEL_UNIT
        k = self._per_count()
        return Move(self.axis, self._to_axis(goal), speed * k, accel * k)

    def halt(self) -> None:
        self.axis.halt()

    def set_position(self, position: float) -> None:
        """Teleport (a knock, or a test's starting pose)."""
        self.axis.set_position(self._to_axis(position))

    def power_cycle(self) -> None:
        """Lose RAM: torque off, stopped where it is, nothing staged."""
        self.halt()
        self.table[ADDR_TORQUE] = 0
        self.staged = None

    # -- the table -----------------------------------------------------------------------

    def _refresh(self) -> None:
        pos = round(self.position())
        self.table[ADDR_PRESENT : ADDR_PRESENT + 2] = _sign_magnitude(pos).to_bytes(2, "little")
        speed = _sign_magnitude(round(self.speed())).to_bytes(2, "little")
        self.table[ADDR_PRESENT + 2 : ADDR_PRESENT + 4] = speed
        self.table[ADDR_MOVING] = 1 if self.moving() else 0
        self.table[65] = self.alarm

    def read(self, address: int, length: int) -> bytes:
        self._refresh()
        return bytes(self.table[address : address + length]).ljust(length, b"\x00")

    def write(self, address: int, data: bytes, starts: list[Move] | None = None) -> None:
        """Write the table; a move it asks for starts now, or is added to ``starts`` for the
        caller to start with others' (a sync write's joints start at one instant)."""
        span = range(address, min(address + len(data), len(self.table)))
        for a, value in zip(span, data, strict=False):
            if a not in _READ_ONLY:
                self.table[a] = value
        if ADDR_TORQUE in span and not self.torque:
            self.halt()
        elif self.torque and any(a in span for a in range(ADDR_TORQUE, ADDR_GOAL_SPEED + 2)):
            if starts is None:
                self._start()
            else:
                starts.append(self.planned())
