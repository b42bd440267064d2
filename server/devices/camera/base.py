"""What every camera shares: the frame stream, waiting for a fresh frame, and its faults.

A grabber (``OpenCvCamera``, ``InProcessCamera``) only starts and stops a producer that
grabs in a worker thread and hands frames to ``_push`` on the event loop. The health of
the stream is judged here: no frames within ``frame_timeout_s``, ``frozen_after`` identical
frames in a row, or a black frame each latch a fault. The fault drops the connection, so the
device task reopens the source with backoff; once frames are good again the camera is
connected but stays latched until ``reset``.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from abc import abstractmethod
from collections import deque
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from server.devices.base import Device
from server.devices.camera.config import CameraConfig
from server.devices.camera.frame import Frame
from server.devices.errors import DeviceError, DeviceTimeout, NotReady
from server.devices.events import EventBus

RECENT_FRAMES = 8
"""Frames kept so that ``wait_frame`` can return the *first* frame after an instant."""


class FrameFault(DeviceError):
    """Frames arrive but cannot be trusted: frozen or black."""


@dataclass(frozen=True)
class Grab:
    """A frame as a worker thread hands it over, with the checks done off the loop."""

    image: np.ndarray
    mean: float
    same_as_previous: bool


def as_grey(raw: np.ndarray) -> np.ndarray:
    """A private, read-only uint8 grey copy of whatever a source produced."""
    if raw.ndim == 3 and raw.shape[2] == 1:
        raw = raw[:, :, 0]
    if raw.ndim == 3:
        code = cv2.COLOR_BGRA2GRAY if raw.shape[2] == 4 else cv2.COLOR_BGR2GRAY
        grey = cv2.cvtColor(np.ascontiguousarray(raw, dtype=np.uint8), code)
    elif raw.ndim == 2:
        # A copy even when nothing converts: the source may reuse its buffer.
        grey = np.array(np.clip(raw, 0, 255) if raw.dtype != np.uint8 else raw, dtype=np.uint8)
    else:
        raise ValueError(f"a frame must be HxW or HxWxC, not shape {raw.shape}")
    grey.flags.writeable = False
    return grey


class FrameCheck:
    """Per-session checks run in the worker thread (kept off the event loop)."""

    def __init__(self) -> None:
        self._previous: np.ndarray | None = None

    def __call__(self, image: np.ndarray) -> Grab:
        prev, self._previous = self._previous, image
        same = prev is not None and prev.shape == image.shape and np.array_equal(prev, image)
        # Every fourth pixel is plenty to tell a black frame.
        mean = float(image[::4, ::4].mean())
        return Grab(image, mean, same)


class CameraBase(Device):
    kind = "camera"

    def __init__(self, name: str, config: CameraConfig, bus: EventBus | None = None) -> None:
        super().__init__(name, bus, config.poll_interval_s)
        self.config = config
        self._recent: deque[Frame] = deque(maxlen=RECENT_FRAMES)
        self._seq = 0
        self._session = 0
        self._frame_event = asyncio.Event()
        self._last_arrival: float | None = None
        """Monotonic instant the last frame arrived (not its exposure)."""
        self._connect_started = time.monotonic()
        self._same_run = 0
        self._problem: str | None = None
        self._fps: float | None = None

    # -- what a grabber implements ------------------------------------------------------------

    @abstractmethod
    async def _start_source(self, session: int) -> None:
        """Open the source and start producing; frames go to ``_push(session, ...)``."""

    @abstractmethod
    async def _stop_source(self) -> None:
        """Stop producing and release the source; must not raise."""

    # -- frames -----------------------------------------------------------------------------------

    def latest(self) -> Frame | None:
        """The newest frame (also while faulted, so that a view can show what went wrong)."""
        return self._recent[-1] if self._recent else None

    async def wait_frame(self, after: float, timeout: float) -> Frame:
        """The first frame exposed after the monotonic instant ``after``.

        Look-and-move asks for a frame taken after the arm stopped. Raises DeviceTimeout when
        none comes within ``timeout`` seconds, NotReady while the camera is faulted.
        """
        deadline = time.monotonic() + timeout
        while True:
            if self.fault is not None:
                raise NotReady(f"{self.name} is faulted: {self.fault} (reset it first)")
            for frame in self._recent:  # oldest first
                if frame.t_exposure > after:
                    return frame
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise DeviceTimeout(
                    f"{self.name}: no frame exposed after the given instant within {timeout:.1f} s"
                )
            event = self._frame_event
            with contextlib.suppress(TimeoutError):
                await _wait(event, remaining)

    def _push(self, session: int, grab: Grab, t_exposure: float) -> None:
        """Take a frame from a producer; runs on the event loop."""
        if session != self._session:
            return  # a late frame from a source already stopped
        now = time.monotonic()
        if self._last_arrival is not None:
            dt = now - self._last_arrival
            if dt > 0:
                rate = 1.0 / dt
                self._fps = rate if self._fps is None else 0.9 * self._fps + 0.1 * rate
        self._last_arrival = now
        self._same_run = self._same_run + 1 if grab.same_as_previous else 1
        # Latched here, at the frame, not at the next poll: a control loop waiting for this
        # very frame must get the fault, not the frame (a grasp then ends faulted, not lost).
        # The problem is also kept until the device task raises it (``_poll``), which drops
        # the source for a fresh start.
        if self._problem is None:
            if self._same_run >= self.config.frozen_after:
                self._problem = f"frozen: {self._same_run} identical frames in a row"
            elif grab.mean < self.config.black_level:
                self._problem = (
                    f"black frame: mean grey level {grab.mean:.1f} "
                    f"below {self.config.black_level:g}"
                )
            if self._problem is not None:
                self.latch(self._problem)
        self._seq += 1
        self._recent.append(Frame(grab.image, t_exposure, self._seq, self.name))
        self._wake()

    def _wake(self) -> None:
        event, self._frame_event = self._frame_event, asyncio.Event()
        event.set()

    def _reset_health(self) -> None:
        self._last_arrival = None
        self._connect_started = time.monotonic()
        self._same_run = 0
        self._problem = None
        self._fps = None

    # -- the device contract ---------------------------------------------------------------------

    async def _connect(self) -> None:
        self._session += 1
        self._reset_health()
        await self._start_source(self._session)
        timeout = self.config.frame_timeout_s
        deadline = time.monotonic() + timeout
        while self._last_arrival is None:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise DeviceTimeout(f"no frames from {self.config.source} within {timeout:.1f} s")
            event = self._frame_event
            with contextlib.suppress(TimeoutError):
                await _wait(event, remaining)

    async def _disconnect(self) -> None:
        self._session += 1  # whatever the old producer still sends is dropped
        await self._stop_source()

    async def _home(self) -> None:
        """A camera has nothing to reference."""

    async def _halt(self) -> None:
        """A camera does not move."""

    async def _poll(self) -> bool:
        if self._problem is not None:
            problem, self._problem = self._problem, None
            raise FrameFault(problem)
        since = self._last_arrival if self._last_arrival is not None else self._connect_started
        silent = time.monotonic() - since
        if silent > self.config.frame_timeout_s:
            raise DeviceTimeout(f"no frames for {silent:.1f} s")
        return False

    def latch(self, message: str) -> None:
        super().latch(message)
        self._wake()  # a waiter in wait_frame must learn of the fault now, not at its timeout

    async def reset(self) -> None:
        # A problem still pending from a frame before the reset is stale (it would latch the
        # camera again at the next poll), and so is a run of identical frames counted before
        # it (one more frame grabbed before the cause was cleared would finish the run); a
        # condition that persists shows again in the next frames.
        self._problem = None
        self._same_run = 0
        await super().reset()

    def position(self) -> dict[str, Any]:
        return {}

    def info(self) -> dict[str, Any]:
        return {"source": self.config.source, "fps": self.config.fps}

    def snapshot(self) -> dict[str, Any]:
        snap = super().snapshot()
        frame = self.latest()
        snap["frames"] = {
            "seq": self._seq,
            "fps": None if self._fps is None else round(self._fps, 2),
            "age_s": None if frame is None else round(time.monotonic() - frame.t_exposure, 3),
            "width": None if frame is None else frame.width,
            "height": None if frame is None else frame.height,
        }
        return snap


async def _wait(event: asyncio.Event, timeout: float) -> None:
    # asyncio.timeout rather than wait_for, which on 3.11 can lose a cancel (see serial_line).
    async with asyncio.timeout(timeout):
        await event.wait()
