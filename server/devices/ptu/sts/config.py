"""Configuration of a pan-tilt head made of two Feetech STS3215 servos."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from server.devices.feetech.config import DEFAULT_BAUDRATE, FeetechBusConfig
from server.devices.serial_line import SerialConfig


@dataclass(frozen=True)
class StsPanTiltConfig:
    type: str = "sts_pan_tilt"
    PORT_KEY: ClassVar[str] = "bus"
    serial: SerialConfig = field(
        default_factory=lambda: SerialConfig(baudrate=DEFAULT_BAUDRATE, timeout_s=0.1)
    )
    """The bus adapter's port: the arm's (the bus is shared, transactions never interleave)
    or one of the head's own."""
    retries: int = 2
    ids: tuple[int, int] = (7, 8)
    """Servo ids of pan and tilt: 7, 8 for the left head, 9, 10 for the right by default."""
    zero_raw: tuple[int, int] = (2048, 2048)
    """Counts at pan 0 and tilt 0 (nominal: the head needs no calibration either)."""
    direction: tuple[int, int] = (1, 1)
    """+1: counts grow with the angle (pan toward +y, tilt up), -1: the other way."""
    pan_limits_deg: tuple[float, float] = (-90.0, 90.0)
    tilt_limits_deg: tuple[float, float] = (-60.0, 45.0)
    """The head's limits; narrowed further by the servos' own angle limits, read at connect."""
    speed_deg_s: float = 60.0
    acceleration: int = 20
    """``acceleration`` register (100 steps/s² a unit; 20 is about 176°/s²)."""
    move_timeout_s: float = 10.0
    poll_interval_s: float = 0.2

    def __post_init__(self) -> None:
        if (
            len(self.ids) != 2
            or len(set(self.ids)) != 2
            or not all(0 <= i <= 253 for i in self.ids)
        ):
            raise ValueError(f"ids must be two distinct servo ids 0..253, got {list(self.ids)}")
        if len(self.zero_raw) != 2 or any(not 0 <= z <= 4095 for z in self.zero_raw):
            raise ValueError(f"zero_raw must be two counts 0..4095, got {list(self.zero_raw)}")
        if len(self.direction) != 2 or any(d not in (1, -1) for d in self.direction):
            raise ValueError(f"direction values must be 1 or -1, got {list(self.direction)}")
        for name in ("pan_limits_deg", "tilt_limits_deg"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{name} must be (low, high) with low < high, got {lo, hi}")
        if not 0 < self.speed_deg_s <= 360 or not 0 <= self.acceleration <= 254:
            raise ValueError("speed_deg_s must be in (0, 360], acceleration 0..254")
        if self.move_timeout_s <= 0 or self.poll_interval_s <= 0 or self.retries < 0:
            raise ValueError("timeouts and the poll interval must be > 0, retries >= 0")

    def bus(self) -> FeetechBusConfig:
        s = self.serial
        return FeetechBusConfig(s.port, s.baudrate, s.timeout_s, self.retries)
