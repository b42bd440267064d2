"""A camera fed by a function in this process: the embedded simulated rig's renderer."""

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

    async def _start_source(self, session: int) -> None:
        # A thread of its own: rendering must neither block the loop nor wait behind other
        # work in the default executor.
        self._executor = ThreadPoolExecutor(1, thread_name_prefix=f"camera-{self.name}")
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

    def _grab(self, check: FrameCheck) -> Grab | None:
        raw = self._source()
        return None if raw is None else check(as_grey(raw))
