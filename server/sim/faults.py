"""Fault switches, one per simulated device.

A switch holds a mode (``no_answer``, ``garbage``, ``disconnect``, ``delay``, ``error`` for
serial devices; ``no_frames``, ``frozen``, ``black`` for cameras) for the next ``count``
commands (or frames), or until cleared when ``count`` is None.
"""

from __future__ import annotations

from dataclasses import dataclass

SERIAL_MODES = ("no_answer", "garbage", "disconnect", "delay", "error")
CAMERA_MODES = ("no_frames", "frozen", "black")


@dataclass
class Fault:
    mode: str
    count: int | None = None  # None: until cleared
    delay_s: float = 1.0


class FaultSwitch:
    def __init__(self, modes: tuple[str, ...] = SERIAL_MODES) -> None:
        self.modes = modes
        self._fault: Fault | None = None

    def set(self, mode: str, count: int | None = None, delay_s: float = 1.0) -> None:
        if mode not in self.modes:
            expected = ", ".join(self.modes)
            raise ValueError(f"unknown fault mode {mode!r}; expected one of {expected}")
        if count is not None and count < 1:
            raise ValueError("count must be >= 1 (or omitted for 'until cleared')")
        if delay_s < 0:
            raise ValueError("delay_s must be >= 0")
        self._fault = Fault(mode, count, delay_s)

    def clear(self) -> None:
        self._fault = None

    @property
    def active(self) -> Fault | None:
        return self._fault

    def take(self) -> Fault | None:
        """The fault that applies to the command (or frame) at hand; counts it down."""
        f = self._fault
        if f is None:
            return None
        if f.count is not None:
            f.count -= 1
            if f.count <= 0:
                self._fault = None
        return f
