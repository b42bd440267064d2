"""The simulated cameras as MJPEG over HTTP: one frame producer per camera, many viewers.

A ``FrameProducer`` renders and JPEG-encodes each frame once, in a worker thread (rendering
takes milliseconds and must not stall the event loop that also runs the serial emulators),
at up to ``fps`` frames per second, and only while someone watches: a frame fault counted in
frames then counts frames somebody got. Viewers read the latest encoded frame; one that is
slow to take it just misses the frames in between. A ``None`` from the source (the
``no_frames`` fault) publishes nothing, so the stream goes quiet as a dead grabber would.

The stream's form and writer are ``server.mjpeg``'s, shared with the daemon's own cameras.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections.abc import AsyncIterator, Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from aiohttp import web

from server.mjpeg import LatestPart, encode_jpeg, multipart_part, stream

log = logging.getLogger("graspd.sim")

DEFAULT_FPS = 25.0
JPEG_QUALITY = 90
ERROR_PAUSE_S = 0.5  # after a failed render, so a broken source does not spin a core


@dataclass(frozen=True)
class Frame:
    seq: int
    jpeg: bytes
    part: bytes
    """The whole multipart part (boundary, headers, JPEG, CR LF), built once for all viewers."""
    wall_time: float


class FrameProducer:
    """Renders one camera on demand at up to ``fps``; viewers wait for newer frames."""

    def __init__(
        self,
        name: str,
        source: Callable[[], np.ndarray | None],
        *,
        fps: float = DEFAULT_FPS,
        quality: int = JPEG_QUALITY,
    ) -> None:
        if fps <= 0:
            raise ValueError("fps must be > 0")
        self.name = name
        self._source = source
        self._period = 1.0 / fps
        self._quality = quality
        # One thread per camera: the renderer is not shared between threads, and the two
        # cameras render side by side.
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"sim-{name}")
        self._parts: LatestPart[Frame] = LatestPart()
        self._demand = 0
        self._wanted = asyncio.Event()
        self._task: asyncio.Task[None] | None = None
        self.frames_produced = 0

    @property
    def seq(self) -> int:
        """Sequence number of the latest frame (0: none yet)."""
        return self._parts.seq

    @property
    def latest(self) -> Frame | None:
        return self._parts.latest

    def start(self) -> None:
        self._task = asyncio.create_task(self._run(), name=f"producer-{self.name}")

    async def close(self) -> None:
        await self._parts.close()
        self._wanted.set()
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        # A render in flight finishes in milliseconds; waiting for it keeps close orderly.
        self._executor.shutdown(wait=True)

    @contextlib.asynccontextmanager
    async def watching(self) -> AsyncIterator[None]:
        """Frames are produced while at least one ``watching`` block is open."""
        self._demand += 1
        self._wanted.set()
        try:
            yield
        finally:
            self._demand -= 1

    async def next_part(self, after: int) -> Frame | None:
        """The latest frame once its ``seq`` exceeds ``after``; None when closing."""
        return await self._parts.next_part(after)

    def _grab(self) -> bytes | None:
        # Runs in the worker thread: render (faults applied) and encode.
        img = self._source()
        if img is None:
            return None
        return encode_jpeg(img, self._quality)

    async def _publish(self, jpeg: bytes) -> None:
        self.frames_produced += 1
        await self._parts.publish(Frame(self.seq + 1, jpeg, multipart_part(jpeg), time.time()))

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        due = loop.time()
        while not self._parts.closed:
            if self._demand == 0:
                self._wanted.clear()
                await self._wanted.wait()
                due = loop.time()
                continue
            try:
                jpeg = await loop.run_in_executor(self._executor, self._grab)
            except Exception:
                log.exception("event=render_failed camera=%s", self.name)
                await asyncio.sleep(ERROR_PAUSE_S)
                due = loop.time()
                continue
            if jpeg is not None:
                await self._publish(jpeg)
            due += self._period
            now = loop.time()
            if due < now:
                due = now  # fell behind (slow machine): no burst to catch up
            await asyncio.sleep(due - now)


async def stream_handler(request: web.Request, producer: FrameProducer) -> web.StreamResponse:
    """``multipart/x-mixed-replace`` for as long as the viewer stays."""
    return await stream(request, producer)


async def snapshot(producer: FrameProducer, timeout_s: float) -> Frame | None:
    """A frame rendered after this call began (None if none came within ``timeout_s``)."""
    async with producer.watching():
        try:
            return await asyncio.wait_for(producer.next_part(producer.seq), timeout_s)
        except TimeoutError:
            return None
