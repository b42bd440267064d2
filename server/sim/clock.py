"""Device time for the simulated rig.

Motion in the emulators is planned in device seconds. ``time_scale`` maps them to wall time:
1 is real time, 0.1 ten times faster, 0 instantaneous (every motion is finished the moment
it starts), which experiments use to run as fast as the code allows.
"""

from __future__ import annotations

import asyncio
import math
import time


class SimClock:
    def __init__(self, time_scale: float = 1.0) -> None:
        if time_scale < 0:
            raise ValueError("time_scale must be >= 0")
        self.time_scale = time_scale

    @staticmethod
    def now() -> float:
        """Wall-clock instant (monotonic seconds); motion start times are recorded in it."""
        return time.monotonic()

    def device_elapsed(self, since: float) -> float:
        """Device seconds elapsed since the wall instant ``since`` (inf when time_scale is 0)."""
        if self.time_scale == 0:
            return math.inf
        return max(0.0, (time.monotonic() - since) / self.time_scale)

    def wall_seconds(self, device_seconds: float) -> float:
        """Wall seconds that ``device_seconds`` of motion take."""
        if math.isinf(device_seconds):
            return math.inf
        return device_seconds * self.time_scale

    async def sleep_device(self, device_seconds: float) -> None:
        """Sleep for a span of device time (yields once even when it is zero)."""
        wall = self.wall_seconds(max(0.0, device_seconds))
        await asyncio.sleep(wall if math.isfinite(wall) else 0.0)
