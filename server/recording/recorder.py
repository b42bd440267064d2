"""The recorder: grasps (or everything) to MCAP files that Foxglove opens.

Channels (``channels.CHANNELS``, the same as the live Foxglove server's; JSON, with JSON
schemas): ``/devices/state`` (every device's state as a file opens, then each change),
``/grasp/event`` (start, ballistic), ``/grasp/repetition`` (per repetition: what the
controller saw, estimated and commanded), ``/grasp/outcome``; and at ``frame_rate_hz`` while
a file is open, the frames of both cameras as JPEG (``foxglove.CompressedImage`` on
``/camera/left``, ``/camera/right``), the rig's frames (``foxglove.FrameTransform`` on
``/tf``) and the scene (``foxglove.SceneUpdate`` on ``/scene``; see ``rig_frames``).

Modes: ``grasps``, one file per grasp from its start to its outcome, named by the start time
(UTC) and the grasp id; ``all``, one file from ``start`` to ``close``.

Threads: the event loop only collects; one worker thread of the recorder's own encodes the
JPEGs and writes, in the order things happened. The file is flushed every
``flush_interval_s``, so a crash loses at most that much (plus what waits in the queue).
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, Literal

from server.daemon.control import ControlService
from server.daemon.supervisor import Supervisor
from server.devices.camera.frame import Frame
from server.devices.events import StateEvent
from server.recording.channels import CHANNELS, DEVICE_STATE, camera_topic
from server.recording.mcap_file import McapFile
from server.recording.messages import DeviceStateMessage
from server.recording.sample import (
    GraspTrack,
    compressed_image,
    device_states,
    exposure_unix,
    new_frames,
    rig_messages,
)

log = logging.getLogger("graspd.recording")

Mode = Literal["grasps", "all"]
__all__ = ["CHANNELS", "Mode", "Recorder", "file_name"]


def file_name(mode: Mode, grasp_id: str | None, unix_time: float) -> str:
    """``20250101T120000.123Z-grasp-<id>.mcap``, or ``...-all.mcap``: sorted by time."""
    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime(unix_time))
    ms = int(unix_time * 1000) % 1000
    what = f"grasp-{grasp_id}" if mode == "grasps" else "all"
    return f"{stamp}.{ms:03d}Z-{what}.mcap"


class Recorder:
    def __init__(
        self,
        supervisor: Supervisor,
        control: ControlService,
        directory: Path | str,
        mode: Mode = "grasps",
        *,
        frame_rate_hz: float = 5.0,
        jpeg_quality: int = 80,
        flush_interval_s: float = 0.5,
        max_queued_frames: int = 8,
    ) -> None:
        if mode not in ("grasps", "all"):
            raise ValueError("mode must be 'grasps' or 'all'")
        if frame_rate_hz <= 0 or flush_interval_s <= 0:
            raise ValueError("frame_rate_hz and flush_interval_s must be positive")
        self.supervisor = supervisor
        self.control = control
        self.directory = Path(directory)
        self.mode: Mode = mode
        self.frame_rate_hz = frame_rate_hz
        self.jpeg_quality = jpeg_quality
        self.flush_interval_s = flush_interval_s
        self.max_queued_frames = max_queued_frames
        """Frames waiting for the writer beyond this are dropped (a slow disk must not grow
        the queue without bound)."""
        self.files: list[Path] = []
        """Every file opened, oldest first."""
        self.dropped_frames = 0
        self._file: McapFile | None = None
        self._grasp = GraspTrack()
        self._last_seq: dict[str, int] = {}
        self._frame_jobs: list[Future[None]] = []
        self._io: ThreadPoolExecutor | None = None
        self._task: asyncio.Task[None] | None = None
        self._unsubscribe: list[Callable[[], None]] = []

    # -- lifecycle -----------------------------------------------------------------------------

    async def start(self) -> None:
        self._io = ThreadPoolExecutor(1, thread_name_prefix="recorder")
        self._unsubscribe = [
            self.supervisor.bus.subscribe(self._on_state),
            self.control.subscribe(self._on_control),
        ]
        if self.mode == "all":
            self._open(None)
        self._task = asyncio.create_task(self._run(), name="recorder")
        log.info("event=recording directory=%s mode=%s", self.directory, self.mode)

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
            self._task = None
        for unsubscribe in self._unsubscribe:
            unsubscribe()
        self._unsubscribe = []
        if self._file is not None:
            self._close_file()
        await self.drain()
        if self._io is not None:
            self._io.shutdown(wait=False)
            self._io = None

    async def drain(self) -> None:
        """Wait until everything handed to the writer so far is written."""
        if self._io is not None:
            await asyncio.wrap_future(self._io.submit(lambda: None))

    @property
    def current(self) -> Path | None:
        """The file being written, if any."""
        return None if self._file is None else self._file.path

    # -- files (event loop; the work goes to the writer thread, in order) -------------------------

    def _submit(self, fn: Callable[..., None], *args: Any) -> Future[None] | None:
        if self._io is None:
            return None
        future = self._io.submit(fn, *args)
        future.add_done_callback(_log_failure)
        return future

    def _open(self, grasp_id: str | None) -> None:
        now = time.time()
        path = self.directory / file_name(self.mode, grasp_id, now)
        self._file = McapFile(path, CHANNELS)
        self.files.append(path)
        self._last_seq.clear()  # the file's first frames are the ones current now
        self._submit(self._file.open)
        # The starting point, so that a file read on its own tells each device's state.
        for msg in device_states(self.supervisor, now):
            self._write(DEVICE_STATE, msg, now)
        self._sample()
        log.info("event=recording_file path=%s", path)

    def _close_file(self) -> None:
        file, self._file = self._file, None
        if file is not None:
            self._submit(file.close)

    def _write(self, topic: str, message: Any, unix_time: float) -> None:
        if self._file is not None:
            self._submit(self._file.write, topic, int(unix_time * 1e9), message)

    # -- what is recorded -------------------------------------------------------------------------

    def _on_state(self, event: StateEvent) -> None:
        self._write(DEVICE_STATE, DeviceStateMessage.from_event(event), event.time)

    def _on_control(self, kind: str, data: dict[str, Any]) -> None:
        published = self._grasp.on_control(kind, data)  # first: a new file shows the new grasp
        if kind == "grasp_started" and self.mode == "grasps":
            self._close_file()  # an outcome never came: keep what there is
            self._open(str(data["id"]))
        for topic, message, at in published:
            self._write(topic, message, at)
        if kind == "grasp_outcome" and self.mode == "grasps":
            self._close_file()

    async def _run(self) -> None:
        frame_period = 1.0 / self.frame_rate_hz
        next_frame = next_flush = time.monotonic()
        while True:
            now = time.monotonic()
            try:
                if now >= next_frame:
                    next_frame = max(next_frame + frame_period, now)
                    self._sample()
                if self._file is not None and now >= next_flush:
                    next_flush = now + self.flush_interval_s
                    self._submit(self._file.flush)
            except Exception:
                log.exception("event=recording_tick_failed")
            wake = next_frame if self._file is None else min(next_frame, next_flush)
            await asyncio.sleep(max(0.0, wake - time.monotonic()))

    def _sample(self) -> None:
        """The cameras' new frames, the rig's frames and the scene, into the open file."""
        file = self._file
        if file is None:
            return
        for topic, message, at in rig_messages(self.supervisor, self._grasp, time.time()):
            self._write(topic, message, at)
        self._frame_jobs = [j for j in self._frame_jobs if not j.done()]
        for side, frame in new_frames(self.supervisor, self._last_seq):
            if len(self._frame_jobs) >= self.max_queued_frames:
                self.dropped_frames += 1
                continue
            job = self._submit(self._write_frame, file, side, frame, exposure_unix(frame))
            if job is not None:
                self._frame_jobs.append(job)

    def _write_frame(self, file: McapFile, side: str, frame: Frame, exposed: float) -> None:
        """Writer thread: the JPEG is encoded here, never on the event loop."""
        msg = compressed_image(frame, exposed, self.jpeg_quality)
        file.write(camera_topic(side), int(exposed * 1e9), msg)


def _log_failure(future: Future[None]) -> None:
    if not future.cancelled() and future.exception() is not None:
        log.error("event=recording_job_failed error=%r", future.exception())
