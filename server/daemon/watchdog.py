"""The control loops' watchdog: a loop that moves devices must keep beating.

A beat is a look: the frame pair a control loop waits for before each step (the watchdog
hands the loops camera handles that beat when a frame comes). The grasp loop is watched
while a grasp runs, otherwise the vergence loop while it is switched on. Between two looks
there is at most one step's computation and one motion, so a loop that does not beat for
``stall_s`` is stuck (a feature extraction or an estimate that never returns, a wait on
something that never comes). Then every moving device is latched with the fault
``watchdog: <loop> stalled`` and halted: the supervisor's halt-all follows, the grasp ends
``faulted``, and nothing moves until ``reset``.

Nothing is watched while the e-stop is latched or a device is faulted: everything is halted
then, and the loops are held or paused, so their silence is expected. The watchdog runs on
the event loop: it catches a loop task that stalls, not an event loop that is blocked.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from typing import Any, cast

from server.daemon.supervisor import Supervisor
from server.devices.camera.base import CameraBase
from server.devices.camera.frame import Frame

log = logging.getLogger("graspd.watchdog")

CHECK_S = 0.1


class _BeatingCamera:
    """A camera handle for the control loops: ``wait_frame`` beats the watchdog."""

    def __init__(self, camera: CameraBase, beat: Callable[[], None]) -> None:
        self._camera = camera
        self._beat = beat

    async def wait_frame(self, after: float, timeout: float) -> Frame:
        frame = await self._camera.wait_frame(after=after, timeout=timeout)
        self._beat()
        return frame

    def __getattr__(self, name: str) -> Any:
        return getattr(self._camera, name)


class Watchdog:
    def __init__(
        self,
        supervisor: Supervisor,
        watched: Callable[[], str | None],
        stall_s: float,
        check_s: float = CHECK_S,
    ) -> None:
        """``watched``: the name of the loop that moves devices now (None: none does);
        ``stall_s``: ``control.watchdog_stall_s``, whose default says why 10 s."""
        self.supervisor = supervisor
        self.watched = watched
        self.stall_s = stall_s
        self.check_s = check_s
        self.trips: list[dict[str, Any]] = []
        self._last_beat = time.monotonic()
        self._current: str | None = None

    def beat(self) -> None:
        self._last_beat = time.monotonic()

    def cameras(self, cameras: dict[str, CameraBase]) -> dict[str, CameraBase]:
        """The loops' camera handles: the same cameras, beating on every frame they wait for."""
        return {s: cast(CameraBase, _BeatingCamera(c, self.beat)) for s, c in cameras.items()}

    def _healthy(self) -> bool:
        sup = self.supervisor
        return not sup.estopped and all(d.fault is None for d in sup.devices.values())

    async def run(self) -> None:
        while True:
            await asyncio.sleep(self.check_s)
            loop = self.watched() if self._healthy() else None
            now = time.monotonic()
            if loop != self._current:
                self._current = loop
                self._last_beat = now  # a loop newly watched gets a whole period
                continue
            if loop is not None and now - self._last_beat > self.stall_s:
                await self._trip(loop, now - self._last_beat)

    async def _trip(self, loop: str, silent_s: float) -> None:
        message = f"watchdog: {loop} stalled"
        log.error("event=watchdog_trip loop=%s silent_s=%.1f", loop, silent_s)
        self.trips.append({"loop": loop, "silent_s": silent_s, "time": time.time()})
        self._current = None
        # Latch first, so that no driver takes another motion command, then halt them all.
        for device in self.supervisor.devices.values():
            if device.kind != "camera":
                device.latch(message)
        await self.supervisor.halt_all()
