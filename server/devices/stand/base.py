"""The contract of any camera stand: two horizontal camera carriages and a vertical axis.

Positions are millimetres from each axis's reference point: ``left_mm`` and ``right_mm``
along the baseline for the left and right camera, ``height_mm`` upward.
"""

from __future__ import annotations

from abc import abstractmethod
from typing import Any

from server.devices.base import CommandResult, Device

AXIS_NAMES = ("left_mm", "right_mm", "height_mm")


class StandBase(Device):
    kind = "stand"

    @abstractmethod
    async def move_to(
        self,
        left_mm: float | None = None,
        right_mm: float | None = None,
        height_mm: float | None = None,
    ) -> CommandResult:
        """Move the given axes to absolute positions (None: stays); returns when finished."""

    @abstractmethod
    async def move_by(
        self,
        left_mm: float | None = None,
        right_mm: float | None = None,
        height_mm: float | None = None,
    ) -> CommandResult:
        """Move the given axes by offsets; ``requested``/``sent`` hold the offsets."""

    @abstractmethod
    def axes_mm(self) -> dict[str, float | None]:
        """The last known axis positions by ``AXIS_NAMES`` (None before the first read)."""

    def position(self) -> dict[str, Any]:
        return dict(self.axes_mm())
