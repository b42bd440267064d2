"""Who drives each device: one owner of motion at a time.

A grasp, the vergence loop and operator jogs must not drive the same device at once: two
movers interleaving their commands on one unit each learn from (or undo) the other's
motion. Owners are named; the code running a motion names its owner in ``current_owner``
(a context variable, so a grasp's task and everything it awaits carry the grasp's name).

- A device command whose owner does not hold the device takes it for the command's length
  if it is free, and is refused (``DeviceBusy``) if another owner holds it.
- ``vergence`` is a *weak* owner: anyone may take a device from it, and its next command
  then fails at the gate (the loop pauses and tries again later).
- Any other conflict is refused at once: a jog during a grasp, a grasp while jogs are in
  flight.

The check is made twice: when a command starts, and at the gate where its bytes are
written (``Device.motion``), so that a command queued before a take-over never goes out.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Iterator
from contextvars import ContextVar

from server.devices.errors import NotReady

OPERATOR = "operator"
VERGENCE = "vergence"
GRASP = "grasp"
PLACE = "place"
"""A place or a release: it owns the arm for its run, as a grasp owns every mover."""
WEAK_OWNERS = frozenset({VERGENCE})

current_owner: ContextVar[str] = ContextVar("graspd_motion_owner", default=OPERATOR)
"""The owner in whose name the running code moves devices (operator unless set)."""


class DeviceBusy(NotReady):
    """Another owner drives this device now."""


class MotionOwners:
    """The owner of each device and how many of its commands or claims hold it."""

    def __init__(self) -> None:
        self._held: dict[str, tuple[str, int]] = {}

    def owner(self, device: str) -> str | None:
        held = self._held.get(device)
        return held[0] if held is not None else None

    def holds(self, owner: str, device: str) -> bool:
        return self.owner(device) == owner

    def snapshot(self) -> dict[str, str]:
        return {device: owner for device, (owner, _) in self._held.items()}

    def acquire(self, owner: str, devices: Iterable[str]) -> None:
        """Take ``devices`` for ``owner`` (all or none); raises DeviceBusy on a conflict."""
        names = list(devices)
        for name in names:
            other = self.owner(name)
            if other is not None and other != owner and other not in WEAK_OWNERS:
                raise DeviceBusy(f"{name} is driven by the {other} now")
        for name in names:
            held = self._held.get(name)
            count = held[1] if held is not None and held[0] == owner else 0
            self._held[name] = (owner, count + 1)

    def release(self, owner: str, devices: Iterable[str]) -> None:
        """Give back one hold of each device; a device taken over meanwhile stays taken."""
        for name in devices:
            held = self._held.get(name)
            if held is None or held[0] != owner:
                continue
            if held[1] <= 1:
                del self._held[name]
            else:
                self._held[name] = (owner, held[1] - 1)

    @contextlib.contextmanager
    def hold(self, owner: str, devices: Iterable[str]) -> Iterator[None]:
        names = list(devices)
        self.acquire(owner, names)
        try:
            yield
        finally:
            self.release(owner, names)
