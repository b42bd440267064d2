"""A live Foxglove server (``foxglove-sdk``): the same channels as the MCAP recorder
(``server.recording.channels``), published as the daemon runs.

Read-only. It advertises no capability (no client publishing, services or parameters), so a
client can only subscribe; anything a client sends is dropped, and nothing it does reaches a
device. What it serves: every device state change and grasp event as it happens (each
device's state again whenever a client subscribes to ``/devices/state``); while a client
watches them, the cameras' frames as JPEG at ``frame_rate_hz`` and the rig's frames and
scene at ``rig_rate_hz``.

Threads: the SDK serves from threads of its own and calls the listener there; the listener
hands everything to the event loop with ``call_soon_threadsafe``. The loop collects and logs
the small JSON messages; JPEG encoding goes to a worker thread of the service's own.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import foxglove

from server.daemon.control import ControlService
from server.daemon.supervisor import Supervisor
from server.devices.camera.frame import Frame
from server.devices.events import StateEvent
from server.recording.channels import CHANNELS, DEVICE_STATE, SCENE, SIDES, TF, camera_topic
from server.recording.messages import DeviceStateMessage, encode
from server.recording.sample import (
    GraspTrack,
    compressed_image,
    device_states,
    exposure_unix,
    new_frames,
    rig_messages,
)

log = logging.getLogger("graspd.foxglove")

MAX_QUEUED_FRAMES = 4
"""Frames waiting for the encoder beyond this are dropped: a slow client or a busy machine
must not grow a queue."""


class _Listener(foxglove.ServerListener):
    """The SDK's callbacks, from its threads, handed to the event loop."""

    def __init__(self, loop: asyncio.AbstractEventLoop, service: FoxgloveService) -> None:
        self._loop = loop
        self._service = service

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self._loop.call_soon_threadsafe(self._service._subscribed, channel.topic, 1)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        self._loop.call_soon_threadsafe(self._service._subscribed, channel.topic, -1)


class FoxgloveService:
    def __init__(
        self,
        supervisor: Supervisor,
        control: ControlService,
        host: str = "127.0.0.1",
        port: int = 8765,
        *,
        frame_rate_hz: float = 10.0,
        rig_rate_hz: float = 10.0,
        jpeg_quality: int = 80,
    ) -> None:
        """``port`` 0: any free port (see ``port`` once started)."""
        if frame_rate_hz <= 0 or rig_rate_hz <= 0:
            raise ValueError("frame_rate_hz and rig_rate_hz must be positive")
        if not 0 <= port <= 65535:
            raise ValueError("port must be 0-65535")
        self.supervisor = supervisor
        self.control = control
        self.host = host
        self.requested_port = port
        self.port: int | None = None
        """The port bound, once started."""
        self.frame_rate_hz = frame_rate_hz
        self.rig_rate_hz = rig_rate_hz
        self.jpeg_quality = jpeg_quality
        self.subscribers: Counter[str] = Counter()
        """Subscriptions by topic, as the SDK reported them."""
        self.dropped_frames = 0
        self._grasp = GraspTrack()
        self._context: foxglove.Context | None = None
        self._channels: dict[str, foxglove.Channel] = {}
        self._server: Any = None
        self._io: ThreadPoolExecutor | None = None
        self._frame_jobs: list[Future[None]] = []
        self._last_seq: dict[str, int] = {}
        self._task: asyncio.Task[None] | None = None
        self._unsubscribe: list[Callable[[], None]] = []

    # -- lifecycle -----------------------------------------------------------------------------

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        # A context of its own: the channels go to this server only, never to the SDK's
        # global sinks. Kept: the SDK closes the channels of a context that is dropped.
        self._context = context = foxglove.Context()
        self._channels = {
            spec.topic: foxglove.Channel(
                spec.topic,
                schema=foxglove.Schema(
                    name=spec.schema_name, encoding="jsonschema", data=spec.schema_data()
                ),
                message_encoding="json",
                context=context,
            )
            for spec in CHANNELS
        }
        self._io = ThreadPoolExecutor(1, thread_name_prefix="foxglove")
        try:
            self._server = await loop.run_in_executor(
                self._io,
                lambda: foxglove.start_server(
                    name="graspd",
                    host=self.host,
                    port=self.requested_port,
                    capabilities=[],  # read-only: nothing a client sends is accepted
                    server_listener=_Listener(loop, self),
                    context=context,
                ),
            )
        except BaseException:
            self._io.shutdown(wait=False)
            self._io = None
            raise
        self.port = int(self._server.port)
        self._unsubscribe = [
            self.supervisor.bus.subscribe(self._on_state),
            self.control.subscribe(self._on_control),
        ]
        self._task = asyncio.create_task(self._run(), name="foxglove")
        log.info("event=foxglove_listening url=ws://%s:%s", self.host, self.port)

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
            self._task = None
        for unsubscribe in self._unsubscribe:
            unsubscribe()
        self._unsubscribe = []
        io, server = self._io, self._server
        self._io = self._server = None
        if io is not None:
            if server is not None:
                # Behind any frame still being encoded; stop() closes every connection.
                await asyncio.get_running_loop().run_in_executor(io, server.stop)
            io.shutdown(wait=False)
        log.info("event=foxglove_closed")

    # -- publishing (event loop) ------------------------------------------------------------------

    def _log(self, topic: str, message: Any, unix_time: float) -> None:
        self._channels[topic].log(encode(message), log_time=int(unix_time * 1e9))

    def _subscribed(self, topic: str, change: int) -> None:
        self.subscribers[topic] = max(0, self.subscribers[topic] + change)
        if topic == DEVICE_STATE and change > 0:
            # A new client learns each device's state now, not at its next change.
            now = time.time()
            for msg in device_states(self.supervisor, now):
                self._log(DEVICE_STATE, msg, now)

    def _on_state(self, event: StateEvent) -> None:
        self._log(DEVICE_STATE, DeviceStateMessage.from_event(event), event.time)

    def _on_control(self, kind: str, data: dict[str, Any]) -> None:
        for topic, message, at in self._grasp.on_control(kind, data):
            self._log(topic, message, at)

    async def _run(self) -> None:
        frame_period, rig_period = 1.0 / self.frame_rate_hz, 1.0 / self.rig_rate_hz
        next_frame = next_rig = time.monotonic()
        while True:
            now = time.monotonic()
            try:
                if now >= next_frame:
                    next_frame = max(next_frame + frame_period, now)
                    self._frames()
                if now >= next_rig:
                    next_rig = max(next_rig + rig_period, now)
                    if self.subscribers[TF] or self.subscribers[SCENE]:
                        for topic, message, at in rig_messages(
                            self.supervisor, self._grasp, time.time()
                        ):
                            self._log(topic, message, at)
            except Exception:
                log.exception("event=foxglove_tick_failed")
            await asyncio.sleep(max(0.0, min(next_frame, next_rig) - time.monotonic()))

    def _frames(self) -> None:
        watched = {s for s in SIDES if self.subscribers[camera_topic(s)]}
        if not watched or self._io is None:
            return
        self._frame_jobs = [j for j in self._frame_jobs if not j.done()]
        for side, frame in new_frames(self.supervisor, self._last_seq):
            if side not in watched:
                continue
            if len(self._frame_jobs) >= MAX_QUEUED_FRAMES:
                self.dropped_frames += 1
                continue
            job = self._io.submit(self._send_frame, side, frame, exposure_unix(frame))
            job.add_done_callback(_log_failure)
            self._frame_jobs.append(job)

    def _send_frame(self, side: str, frame: Frame, exposed: float) -> None:
        """Worker thread: encoded here, never on the event loop (the SDK's log is
        thread-safe)."""
        self._log(camera_topic(side), compressed_image(frame, exposed, self.jpeg_quality), exposed)


def _log_failure(future: Future[None]) -> None:
    if not future.cancelled() and future.exception() is not None:
        log.error("event=foxglove_frame_failed error=%r", future.exception())
