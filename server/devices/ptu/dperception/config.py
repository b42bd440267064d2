"""Configuration of one pan-tilt unit."""

from __future__ import annotations

from dataclasses import dataclass, field

from server.devices.serial_line import SerialConfig


@dataclass
class PtuConfig:
    type: str = "dperception"
    serial: SerialConfig = field(default_factory=SerialConfig)
    """The port; 9600 8N1 for the real unit and for the emulator."""
    speed_deg_s: float = 60.0
    """Target speed of both axes, set at connect (clipped to the unit's speed bounds)."""
    accel_deg_s2: float = 300.0
    """Acceleration of both axes, set at connect."""
    timeout_s: float = 2.0
    """Reply timeout per command (this one applies, not ``serial.timeout_s``)."""
    reset_on_home: bool = False
    """Send ``R`` (recalibrate: both axes seek their limit switches) when homing. The unit
    calibrates itself at power-up, so homing normally only reads the position."""
    poll_interval_s: float = 0.2
    """Seconds between position polls while the device is idle."""
    set_mode: bool = True
    """At connect, switch the unit to echo on (``EE``: each reply then names its command, so
    late or stray replies cannot be taken for another's) and terse feedback (``FT``). Off:
    the unit is used in whatever mode it is in; every mode is parsed."""
