"""Configuration of a camera stand."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from server.devices.serial_line import SerialConfig


@dataclass
class StandConfig:
    type: str = "isel"
    serial: SerialConfig = field(default_factory=SerialConfig)
    """The controller's serial port (ISEL: 9600 8N1)."""
    speed_mm_s: float = 40.0
    """Speed of every axis in moves, mm/s (the controller accepts 0.3–100 mm/s)."""
    reference_speed_mm_s: float = 20.0
    """Speed toward the reference switches during homing, mm/s."""
    timeout_s: float = 2.0
    """Reply timeout of commands that do not move (init, position, speeds)."""
    move_timeout_s: float = 60.0
    """Reply timeout of a move: the controller answers only once the motion has finished."""
    poll_interval_s: float = 0.5
    """Seconds between position reads while ready."""
    travel_mm: tuple[float, float, float] = (315.0, 315.0, 800.0)
    """Travel of the left, right and vertical axes, mm from their reference switches;
    targets outside are clipped."""

    def __post_init__(self) -> None:
        values = (self.speed_mm_s, self.reference_speed_mm_s, self.timeout_s, self.move_timeout_s)
        if not all(math.isfinite(v) and v > 0 for v in values):
            raise ValueError("speeds and timeouts must be positive")
        if len(self.travel_mm) != 3 or not all(t > 0 for t in self.travel_mm):
            raise ValueError("travel_mm needs three positive lengths")
