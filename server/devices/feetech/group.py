"""A device's servos on a Feetech bus: check, hold, move together, wait, halt.

What the SO-101 arm and an STS pan-tilt head share. Counts in, counts out: angles are the
device's business. Every write that can move passes the device's gate (checked under the
bus lock as the bytes go out); a halt's writes pass none, so that a stop is never refused.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable, Mapping, Sequence

from server.devices.errors import DeviceError, ProtocolError
from server.devices.feetech.bus import FeetechBus, Gate
from server.devices.feetech.control_table import MODEL_STS3215

WAIT_POLL_S = 0.02
STALL_POLLS = 5
"""Polls with no count of progress after which a servo that still says moving has stopped
on something (a jaw on an object)."""


class ServoGroup:
    def __init__(self, name: str, ids: Sequence[int]) -> None:
        self.name = name
        self.ids = list(ids)

    async def check(self, bus: FeetechBus) -> dict[int, tuple[int, int]]:
        """Ping every servo, check it is an STS3215; returns each one's angle limits."""
        limits = {}
        for i in self.ids:
            await bus.ping(i)
            model = await bus.read(i, "model")
            if model != MODEL_STS3215:
                raise ProtocolError(f"{self.name}: servo {i} is model {model}, not an STS3215")
            limits[i] = (await bus.read(i, "min_angle_limit"), await bus.read(i, "max_angle_limit"))
        return limits

    async def present(self, bus: FeetechBus, ids: Sequence[int] | None = None) -> dict[int, int]:
        return await bus.sync_read("present_position", ids or self.ids)

    async def moving(self, bus: FeetechBus, ids: Sequence[int] | None = None) -> bool:
        flags = await bus.sync_read("moving", ids or self.ids)
        return any(flags.values())

    async def hold(self, bus: FeetechBus, acceleration: int, gate: Gate) -> dict[int, int]:
        """Torque on where each servo stands (goal = present first, or it would jump)."""
        here = await self.present(bus)
        await bus.sync_write("acceleration", dict.fromkeys(self.ids, acceleration), gate=gate)
        await bus.sync_write("goal_position", here, gate=gate)
        await bus.sync_write("torque_enable", dict.fromkeys(self.ids, 1), gate=gate)
        return here

    async def go(
        self,
        bus: FeetechBus,
        goals: Mapping[int, int],
        speeds: Mapping[int, int],
        gate: Gate,
    ) -> None:
        """Speeds, then goals, each one sync-write packet (the joints start together)."""
        await bus.sync_write("goal_speed", speeds, gate=gate)
        await bus.sync_write("goal_position", goals, gate=gate)

    async def wait(
        self,
        bus: FeetechBus,
        goals: Mapping[int, int],
        timeout_s: float,
        halted: Callable[[], bool],
    ) -> tuple[dict[int, int], bool]:
        """Poll until the servos stop (or stall, or a halt comes); the last positions and
        whether a halt cut the wait short. DeviceError when the move outlasts ``timeout_s``."""
        ids = list(goals)
        start = time.monotonic()
        last: dict[int, int] = {}
        still = 0
        while True:
            # The flags first: once they say stopped, the positions read after are final.
            moving = await self.moving(bus, ids)
            here = await self.present(bus, ids)
            if halted():
                return here, True
            if not moving:
                return here, False
            still = still + 1 if last and all(abs(here[i] - last[i]) <= 1 for i in ids) else 0
            if still >= STALL_POLLS:
                return here, False
            last = here
            if time.monotonic() - start > timeout_s:
                raise DeviceError(f"{self.name}: move not over after {timeout_s:.1f} s")
            await asyncio.sleep(WAIT_POLL_S)

    async def halt(self, bus: FeetechBus) -> None:
        """Stop where they are: goal = present position (torque stays on: an arm holds)."""
        here = await self.present(bus)
        await bus.sync_write("goal_position", here)
