"""The contract of any pan-tilt head: angles in radians, targets clipped to its limits."""

from __future__ import annotations

from abc import abstractmethod

from server.devices.base import CommandResult, Device


class PanTiltBase(Device):
    kind = "ptu"

    @abstractmethod
    async def move_to(self, pan_rad: float, tilt_rad: float, *, wait: bool = True) -> CommandResult:
        """Move to absolute angles; with ``wait``, return once the head has stopped.

        Targets outside the limits are clipped (the result names the fields); NaN or
        infinite targets raise LimitError."""

    @abstractmethod
    async def move_by(
        self, dpan_rad: float, dtilt_rad: float, *, wait: bool = True
    ) -> CommandResult:
        """Move by offsets from the current angles, clipped like ``move_to``."""

    @abstractmethod
    def angles(self) -> tuple[float, float]:
        """The last known (pan, tilt) in radians; NaN before the first reading."""

    @abstractmethod
    def limits_rad(self) -> dict[str, tuple[float, float]]:
        """``{"pan": (min, max), "tilt": (min, max)}`` in radians; empty before connect."""
