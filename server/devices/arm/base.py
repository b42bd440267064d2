"""The contract every arm driver keeps: Cartesian moves of the gripper point P and the jaws.

Units at this edge: millimetres and degrees, in the robot frame R (docs/rig.md). Cartesian
targets outside the workspace raise ``LimitError`` before anything is sent; a jaw opening
outside the gripper's range is clipped, and the ``CommandResult`` says so.

What the controller needs to know of an arm besides moving it is asked here, not assumed:
the gripper's yaw as the arm reports it (a Movemaster's wrist has no yaw, so its gripper
points radially; a servo-bus arm's may not), the jaw range (from the device), and where to
look for the gripper (poses inside the arm's own workspace).
"""

from __future__ import annotations

from abc import abstractmethod

from server.devices.base import CommandResult, Device
from server.devices.errors import LimitError


class ArmBase(Device):
    kind = "arm"

    @abstractmethod
    async def move_to(
        self, x: float, y: float, z: float, pitch_deg: float = 0.0, roll_deg: float = 0.0
    ) -> CommandResult:
        """Move P to ``(x, y, z)`` mm with the gripper at this pitch and roll; wait for it."""

    @abstractmethod
    async def move_by(self, dx: float, dy: float, dz: float) -> CommandResult:
        """Move P by a Cartesian offset (mm), pitch and roll kept; wait for it."""

    @abstractmethod
    async def set_jaw(self, mm: float) -> CommandResult:
        """Set the jaw opening (mm), clipped to the gripper's range; wait for it."""

    @abstractmethod
    async def open_jaw(self) -> CommandResult:
        """Open the jaws fully."""

    @abstractmethod
    async def close_jaw(self) -> CommandResult:
        """Close the jaws (they stop on whatever is between them)."""

    @abstractmethod
    def pose(self) -> dict[str, float | None]:
        """The last reported pose: ``x_mm, y_mm, z_mm, pitch_deg, roll_deg``."""

    @property
    @abstractmethod
    def jaw_mm(self) -> float | None:
        """The commanded jaw opening (the paper's G_w); None until one was commanded."""

    @property
    @abstractmethod
    def jaw_range_mm(self) -> tuple[float, float]:
        """The narrowest and widest jaw opening this gripper has (also in ``info()``)."""

    @abstractmethod
    def gripper_yaw_rad(self) -> float | None:
        """The gripper's heading about the robot's z axis, as the arm reports it (radians,
        from +x); None before the first reported pose."""

    @abstractmethod
    def search_poses(self) -> list[tuple[float, float, float]]:
        """Where to put P, in this order, to bring the gripper into both cameras' view when
        it is not seen (section 6); every pose inside the arm's workspace."""

    @property
    def floor_mm(self) -> float | None:
        """The lowest z of P this arm accepts (its workspace's floor, in its own frame), or
        None if it cannot tell: the grasp's lowest target sits just above it."""
        return None

    @property
    def fixed_jaw_mm(self) -> float | None:
        """None: the jaws close symmetric about P (a parallel gripper). A distance: one jaw
        stays and the other closes onto it (a pivoting gripper, the SO-101's); the fixed
        jaw's inner face is this far to the gripper's right of P (-y, facing the tips)."""
        return None

    def reachable(self, x: float, y: float, z: float, pitch_deg: float = 0.0) -> tuple[bool, str]:
        """Whether ``move_to(x, y, z, pitch_deg)`` (roll 0) would be accepted, and
        why not: for plans of several moves, checked before the first is sent, by the
        same checks as a move's (``_check_target``), nothing sent."""
        target = {"x_mm": x, "y_mm": y, "z_mm": z, "pitch_deg": pitch_deg, "roll_deg": 0.0}
        try:
            self._check_target(target)
        except LimitError as e:
            return False, str(e)
        return True, "ok"

    def _check_target(self, target: dict[str, float]) -> None:
        """Raise ``LimitError`` if a move to this pose (``x_mm`` ... ``roll_deg``) would be
        refused. An arm that cannot tell accepts it here; its moves are still checked."""

    def _result(
        self,
        requested: dict[str, float],
        sent: dict[str, float],
        interrupted: bool,
        clipped: list[str] | None = None,
    ) -> CommandResult:
        """What a command did: asked, sent after clipping, and where the arm then was."""
        return CommandResult(
            requested, sent, clipped or [], interrupted=interrupted, reached=self.position()
        )
