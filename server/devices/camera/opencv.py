"""A camera read with OpenCV: a device index, a video file, or a stream URL (MJPEG over HTTP).

``cv2.VideoCapture`` blocks, so each connection gets a worker thread that opens the
capture, grabs, converts to grey and hands frames to the event loop with
``call_soon_threadsafe``. The loop never waits on OpenCV.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import threading
import time

import cv2

from server.devices.camera.base import CameraBase, FrameCheck, as_grey
from server.devices.camera.config import CameraConfig
from server.devices.errors import DeviceDisconnected, DeviceTimeout
from server.devices.events import EventBus
from server.devices.registry import DeviceType

log = logging.getLogger("graspd.devices")

OPEN_TIMEOUT_S = 10.0
"""Opening a device or a stream can take seconds (USB enumeration, HTTP connect)."""


def _is_device(source: str) -> bool:
    return source.isdigit()


def _is_url(source: str) -> bool:
    return "://" in source


def open_capture(config: CameraConfig) -> cv2.VideoCapture:
    """Open ``config.source``; blocking, so only ever called from a worker thread."""
    src = config.source
    if _is_device(src):
        cap = cv2.VideoCapture(int(src))
        # Best effort, not every backend honours them: a short queue keeps frames fresh.
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        cap.set(cv2.CAP_PROP_FPS, config.fps)
        return cap
    if _is_url(src):
        # Bounded waits, so that a stalled stream ends the read instead of hanging the thread.
        ms = int(max(config.frame_timeout_s, 1.0) * 1000)
        params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, int(OPEN_TIMEOUT_S * 1000)]
        params += [cv2.CAP_PROP_READ_TIMEOUT_MSEC, ms]
        return cv2.VideoCapture(src, cv2.CAP_FFMPEG, params)
    return cv2.VideoCapture(src)


class OpenCvCamera(CameraBase):
    def __init__(self, name: str, config: CameraConfig, bus: EventBus | None = None) -> None:
        super().__init__(name, config, bus)
        self._thread: threading.Thread | None = None
        self._stop: threading.Event | None = None

    async def _start_source(self, session: int) -> None:
        loop = asyncio.get_running_loop()
        opened: asyncio.Future[str | None] = loop.create_future()
        stop = threading.Event()
        thread = threading.Thread(
            target=self._grab_loop,
            args=(session, loop, opened, stop),
            name=f"camera-{self.name}",
            daemon=True,  # a thread stuck in a driver call must not keep the daemon alive
        )
        self._thread, self._stop = thread, stop
        thread.start()
        try:
            error = await asyncio.wait_for(opened, OPEN_TIMEOUT_S + 1.0)
        except TimeoutError as e:
            what = f"opening {self.config.source} took over {OPEN_TIMEOUT_S:g} s"
            raise DeviceTimeout(what) from e
        if error is not None:
            raise DeviceDisconnected(error)

    async def _stop_source(self) -> None:
        thread, stop = self._thread, self._stop
        self._thread = self._stop = None
        if stop is not None:
            stop.set()
        if thread is not None:
            # The thread releases the capture as it leaves; a read stuck in a driver is
            # bounded by the stream's read timeout, so do not wait for it for long.
            with contextlib.suppress(Exception):
                await asyncio.to_thread(thread.join, 1.0)

    def _grab_loop(
        self,
        session: int,
        loop: asyncio.AbstractEventLoop,
        opened: asyncio.Future[str | None],
        stop: threading.Event,
    ) -> None:
        def resolve(error: str | None) -> None:
            if not opened.done():
                opened.set_result(error)

        src = self.config.source
        try:
            cap = open_capture(self.config)
        except Exception as e:  # cv2.error and friends
            loop.call_soon_threadsafe(resolve, f"cannot open camera source {src}: {e}")
            return
        try:
            if not cap.isOpened():
                loop.call_soon_threadsafe(resolve, f"cannot open camera source {src}")
                return
            loop.call_soon_threadsafe(resolve, None)
            self._read_frames(cap, session, loop, stop)
        except RuntimeError:
            pass  # the event loop closed under us: nobody is listening any more
        except Exception:
            log.exception("device=%s grabber thread failed", self.name)
        finally:
            cap.release()

    def _read_frames(
        self,
        cap: cv2.VideoCapture,
        session: int,
        loop: asyncio.AbstractEventLoop,
        stop: threading.Event,
    ) -> None:
        src = self.config.source
        replay = not _is_device(src) and not _is_url(src)
        period = 1.0 / self.config.fps
        # A live frame was exposed during the frame period before it could be grabbed; a
        # replayed one has no exposure of its own, so it is stamped when it is read.
        latency = 0.0 if replay else period
        check = FrameCheck()
        next_t = time.monotonic()
        while not stop.is_set():
            if not cap.grab():
                # A file replays in a loop, like a camera that never ends; a device or a
                # stream that stops giving frames ends the session (the camera then faults
                # with 'no frames' and reconnects).
                if replay and cap.set(cv2.CAP_PROP_POS_FRAMES, 0) and cap.grab():
                    pass
                else:
                    return
            t_grab = time.monotonic()
            ok, raw = cap.retrieve()
            if not ok or raw is None:
                continue
            grab = check(as_grey(raw))
            loop.call_soon_threadsafe(self._push, session, grab, t_grab - latency)
            if replay:
                next_t += period
                delay = next_t - time.monotonic()
                if delay < -period:
                    next_t = time.monotonic()
                stop.wait(max(0.0, delay))


DEVICE = DeviceType("camera", CameraConfig, OpenCvCamera)
"""The ``opencv`` camera type (``server.devices.registry``)."""
