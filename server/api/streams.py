"""The cameras over HTTP: MJPEG streams and JPEG snapshots, with an optional overlay.

One ``Encoder`` per camera and variant (plain, overlay) encodes each new frame once for all
its viewers, in a worker thread, and only while someone watches. A viewer that is slow to
take frames misses the ones in between; it never holds up the encoder or the others.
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

from server.api.context import API_STATE
from server.api.errors import ApiError, unauthorized
from server.api.overlay import Chosen, overlay
from server.api.registry import Param
from server.control.target import TargetTrack
from server.daemon.supervisor import Supervisor
from server.devices import names
from server.devices.camera.base import CameraBase
from server.devices.camera.frame import Frame
from server.devices.errors import DeviceTimeout, NotReady
from server.mjpeg import LatestPart, encode_jpeg, multipart_part, stream

log = logging.getLogger("graspd.api.streams")

SIDES = ("left", "right")
SNAPSHOT_TIMEOUT_S = 2.0
FRAME_WAIT_S = 1.0
ERROR_PAUSE_S = 0.5  # after a failed encode, so a broken frame does not spin a core
OVERLAY = Param("overlay", "boolean", "Draw blobs, the gripper, the object and the centre.")


@dataclass(frozen=True)
class Encoded:
    seq: int
    """Counts this encoder's frames from 1."""
    frame_seq: int
    """The camera's own frame number."""
    jpeg: bytes
    part: bytes
    """The whole multipart part (boundary, headers, JPEG), built once for every viewer."""
    wall_time: float


def encode(
    image: np.ndarray, with_overlay: bool, quality: int, chosen: Chosen | None = None
) -> bytes:
    return encode_jpeg(overlay(image, chosen=chosen) if with_overlay else image, quality)


class Encoder:
    def __init__(
        self,
        camera: CameraBase,
        with_overlay: bool,
        executor: ThreadPoolExecutor,
        fps: float,
        quality: int,
        chosen: Callable[[], Chosen | None] | None = None,
    ) -> None:
        self.camera = camera
        self.with_overlay = with_overlay
        self._chosen = chosen
        """Where the operator's chosen object is followed in this image, for the overlay."""
        self._executor = executor
        self._period = 1.0 / fps
        self._quality = quality
        self._parts: LatestPart[Encoded] = LatestPart()
        self._viewers = 0
        self._task: asyncio.Task[None] | None = None
        self.encoded = 0
        """Frames encoded in all (for tests: once per frame, not per viewer)."""

    @property
    def seq(self) -> int:
        return self._parts.seq

    @property
    def latest(self) -> Encoded | None:
        return self._parts.latest

    @contextlib.asynccontextmanager
    async def watching(self) -> AsyncIterator[None]:
        """Frames are encoded while at least one ``watching`` block is open."""
        self._viewers += 1
        if self._task is None or self._task.done():
            self._task = asyncio.create_task(self._run(), name=f"encoder-{self.camera.name}")
        try:
            yield
        finally:
            self._viewers -= 1
            if self._viewers == 0 and self._task is not None:
                self._task.cancel()
                self._task = None

    async def next_part(self, after: int) -> Encoded | None:
        """The latest frame once its ``seq`` exceeds ``after``; None when closing."""
        return await self._parts.next_part(after)

    async def close(self) -> None:
        await self._parts.close()
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task

    async def _frame_after(self, last: Frame | None) -> Frame:
        """The camera's newest frame, once there is one newer than ``last``."""
        while True:
            frame = self.camera.latest()
            if frame is not None and (last is None or frame.seq > last.seq):
                return frame
            try:
                after = last.t_exposure if last is not None else 0.0
                await self.camera.wait_frame(after=after, timeout=FRAME_WAIT_S)
            except (NotReady, DeviceTimeout):
                # Faulted or silent: a faulted camera's frames still show what went wrong.
                await asyncio.sleep(0.2)

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        last: Frame | None = None
        while True:
            frame = await self._frame_after(last)
            started = loop.time()
            try:
                chosen = self._chosen() if self._chosen is not None else None
                jpeg = await loop.run_in_executor(
                    self._executor, encode, frame.image, self.with_overlay, self._quality, chosen
                )
            except Exception:
                log.exception("event=encode_failed camera=%s", self.camera.name)
                await asyncio.sleep(ERROR_PAUSE_S)
                continue
            last = frame
            self.encoded += 1
            await self._parts.publish(
                Encoded(self.seq + 1, frame.seq, jpeg, multipart_part(jpeg), time.time())
            )
            # No faster than stream_fps, whatever the camera gives.
            await asyncio.sleep(max(0.0, self._period - (loop.time() - started)))


class CameraStreams:
    def __init__(
        self, supervisor: Supervisor, fps: float, quality: int, target: TargetTrack | None = None
    ) -> None:
        self._supervisor = supervisor
        self._target = target
        self._fps = fps
        self._quality = quality
        # Threads of their own: encoding must not queue the control loops' feature
        # extraction behind it in the default executor.
        self._executor = ThreadPoolExecutor(2, thread_name_prefix="api-jpeg")
        self.encoders: dict[tuple[str, bool], Encoder] = {}

    def encoder(self, side: str, with_overlay: bool) -> Encoder:
        camera = self._supervisor.find(names.camera(side), CameraBase)
        if camera is None:
            raise ApiError(503, "not_ready", f"the rig has no {names.camera(side)}")
        key = (side, with_overlay)
        enc = self.encoders.get(key)
        if enc is None or enc.camera is not camera:
            enc = Encoder(
                camera, with_overlay, self._executor, self._fps, self._quality, self._chosen(side)
            )
            self.encoders[key] = enc
        return enc

    def _chosen(self, side: str) -> Callable[[], Chosen | None] | None:
        target = self._target
        if target is None:
            return None
        return lambda: target.as_dict()[side]

    async def close(self) -> None:
        await asyncio.gather(*(e.close() for e in self.encoders.values()))
        self._executor.shutdown(wait=False, cancel_futures=True)


# -- the handlers ---------------------------------------------------------------------------


def _encoder(request: web.Request, kind: str) -> Encoder:
    api = request.app[API_STATE]
    side = request.match_info["side"]
    # A wrong, used or other route's ticket: 401.
    authed = api.auth.authenticate(request, scope=f"cameras/{side}/{kind}")
    if api.settings.protect_reads and not authed:
        raise unauthorized("this daemon needs a token or a ticket for the cameras")
    unknown = sorted(set(request.query) - {"token", "overlay"})
    if unknown:
        raise ApiError(422, "unknown_field", f"unknown parameter(s) {', '.join(unknown)}")
    with_overlay = bool(OVERLAY.parse(request.query.get("overlay", "0"), text=True))
    return api.streams.encoder(side, with_overlay)


async def stream_handler(request: web.Request) -> web.StreamResponse:
    return await stream(request, _encoder(request, "stream"))


async def snapshot_handler(request: web.Request) -> web.StreamResponse:
    encoder = _encoder(request, "snapshot")
    async with encoder.watching():
        try:
            async with asyncio.timeout(SNAPSHOT_TIMEOUT_S):
                encoded = await encoder.next_part(encoder.seq)
        except TimeoutError:
            encoded = None
    if encoded is None:
        raise ApiError(503, "no_frame", f"no frame within {SNAPSHOT_TIMEOUT_S:g} s")
    return web.Response(
        body=encoded.jpeg, content_type="image/jpeg", headers={"Cache-Control": "no-store"}
    )
