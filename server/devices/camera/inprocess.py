"""A camera fed by a function in this process: the embedded simulated rig's renderer.

Free-running, a thread renders at the configured rate. On demand (``on_demand``), a frame
is rendered when a look asks for one (``wait_frame``), and only then: the frames a trial's
looks get are then the same from run to run, whatever the machine's load.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from server.devices.camera.base import CameraBase, FrameCheck, Grab, as_grey
from server.devices.camera.config import CameraConfig
from server.devices.camera.frame import Frame
from server.devices.errors import DeviceTimeout, NotReady
from server.devices.events import EventBus

log = logging.getLogger("graspd.devices")

FrameSource = Callable[[], np.ndarray | None]
"""Returns the image of the scene now, or None when there is no frame to give."""


class InProcessCamera(CameraBase):
    def __init__(
        self, name: str, config: CameraConfig, bus: EventBus | None, source: FrameSource
    ) -> None:
        super().__init__(name, config, bus)
        self._source = source
        self._producer: asyncio.Task[None] | None = None
        self._executor: ThreadPoolExecutor | None = None
        self._check = FrameCheck()
        self._demand = asyncio.Lock()  # on demand: one render at a time

    async def _start_source(self, session: int) -> None:
        # A thread of its own: rendering must neither block the loop nor wait behind other
        # work in the default executor.
        self._executor = ThreadPoolExecutor(1, thread_name_prefix=f"camera-{self.name}")
        self._check = FrameCheck()
        if self.config.on_demand:
            await self._render(session)  # the first frame proves the source
            return
        self._producer = asyncio.create_task(
            self._produce(session, self._executor), name=f"camera-{self.name}-grab"
        )

    async def _stop_source(self) -> None:
        task, self._producer = self._producer, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
        executor, self._executor = self._executor, None
        if executor is not None:
            executor.shutdown(wait=False, cancel_futures=True)

    async def _produce(self, session: int, executor: ThreadPoolExecutor) -> None:
        loop = asyncio.get_running_loop()
        check = FrameCheck()
        period = 1.0 / self.config.fps
        next_t = time.monotonic()
        failing = False
        while True:
            # Stamped before the call: the render shows the rig at this instant or later.
            t = time.monotonic()
            try:
                grab = await loop.run_in_executor(executor, self._grab, check)
            except Exception:
                # No frame: if it persists the camera faults with 'no frames'. Logged once.
                if not failing:
                    log.exception("device=%s frame source failed", self.name)
                failing = True
                grab = None
            else:
                failing = False
            if grab is not None:
                self._push(session, grab, t)
            next_t += period
            delay = next_t - time.monotonic()
            if delay < -period:
                next_t = time.monotonic()  # fell behind: carry on at the rate, not in a burst
            await asyncio.sleep(max(0.0, delay))

    async def _render(self, session: int) -> Frame | None:
        """On demand: one frame now (None: the source gave none)."""
        executor = self._executor
        if executor is None:
            return None
        async with self._demand:
            t = time.monotonic()
            grab = await asyncio.get_running_loop().run_in_executor(
                executor, self._grab, self._check
            )
            if grab is None:
                return None
            self._push(session, grab, t)
            return self._recent[-1] if self._recent else None

    async def wait_frame(self, after: float, timeout: float) -> Frame:
        if not self.config.on_demand:
            return await super().wait_frame(after, timeout)
        if self.fault is not None:
            raise NotReady(f"{self.name} is faulted: {self.fault} (reset it first)")
        frame = await self._render(self._session)
        if self.fault is not None:  # the frame itself was black or frozen
            raise NotReady(f"{self.name} is faulted: {self.fault} (reset it first)")
        if frame is None or frame.t_exposure <= after:
            raise DeviceTimeout(f"{self.name}: the source gave no frame")
        return frame

    async def _poll(self) -> bool:
        if self.config.on_demand:
            # Frames come only when looked for: silence is no fault here, and a frame
            # rendered just to check would shift the noise of the next look's.
            self._last_arrival = time.monotonic()
        return await super()._poll()

    def _grab(self, check: FrameCheck) -> Grab | None:
        raw = self._source()
        return None if raw is None else check(as_grey(raw))
