"""Camera grabbers: frames, waiting for a fresh frame, and the three stream faults."""

from __future__ import annotations

import asyncio
import itertools
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from aiohttp import web
from conftest import until

from server.devices.camera.base import Grab
from server.devices.camera.config import CameraConfig
from server.devices.camera.inprocess import InProcessCamera
from server.devices.camera.opencv import OpenCvCamera
from server.devices.errors import DeviceTimeout, NotReady
from server.devices.events import DeviceState, EventBus, StateEvent

H, W = 48, 64


def noisy(rng: np.random.Generator) -> np.ndarray:
    """A bright frame with sensor noise: consecutive ones differ."""
    return rng.integers(100, 200, (H, W), dtype=np.uint8)


class FakeSource:
    """A scene whose camera can be switched into each fault."""

    def __init__(self) -> None:
        self.mode = "ok"
        self.rng = np.random.default_rng(1)
        self._frozen = noisy(self.rng)

    def __call__(self) -> np.ndarray | None:
        if self.mode == "no_frames":
            return None
        if self.mode == "frozen":
            return self._frozen
        if self.mode == "black":
            return np.zeros((H, W), np.uint8)
        return noisy(self.rng)


def config(**kw: object) -> CameraConfig:
    base: dict[str, object] = dict(
        source="fake",
        fps=100.0,
        frame_timeout_s=0.3,
        frozen_after=5,
        black_level=8.0,
        poll_interval_s=0.02,
    )
    base.update(kw)
    return CameraConfig(**base)  # type: ignore[arg-type]


@pytest.fixture
async def sim_camera():
    source = FakeSource()
    bus = EventBus()
    events: list[StateEvent] = []
    bus.subscribe(events.append)
    cam = InProcessCamera("camera_left", config(), bus, source)
    await cam.start()
    await until(lambda: cam.state == DeviceState.READY)
    yield cam, source, events
    await cam.close()


async def test_frames_carry_time_seq_and_name(sim_camera):
    cam, _, _ = sim_camera
    seen = []
    for _ in range(5):
        f = cam.latest()
        assert f is not None
        seen.append(f)
        await cam.wait_frame(f.t_exposure, 1.0)
    assert [f.seq for f in seen] == sorted({f.seq for f in seen})
    assert all(a.t_exposure < b.t_exposure for a, b in itertools.pairwise(seen))
    f = seen[-1]
    assert f.camera == "camera_left"
    assert f.image.dtype == np.uint8 and f.image.shape == (H, W)
    assert not f.image.flags.writeable
    assert f.t_exposure <= time.monotonic()
    snap = cam.snapshot()
    assert snap["kind"] == "camera" and snap["state"] == "ready"
    assert snap["frames"]["seq"] >= 5 and snap["frames"]["width"] == W


async def test_wait_frame_returns_the_first_frame_after_the_instant(sim_camera):
    cam, _, _ = sim_camera
    await asyncio.sleep(0.05)
    after = time.monotonic()
    f = await cam.wait_frame(after, 1.0)
    assert f.t_exposure > after
    # Asked late, it still returns the first frame after the instant, not the newest.
    await asyncio.sleep(0.03)
    assert cam.latest().seq > f.seq
    assert (await cam.wait_frame(after, 1.0)).seq == f.seq
    # Any frame before it was exposed before the instant.
    earlier = [g for g in cam._recent if g.seq < f.seq]
    assert all(g.t_exposure <= after for g in earlier)


async def test_wait_frame_times_out_without_new_frames(sim_camera):
    cam, source, _ = sim_camera
    source.mode = "no_frames"
    await asyncio.sleep(0.02)
    with pytest.raises(DeviceTimeout):
        await cam.wait_frame(time.monotonic(), 0.1)


@pytest.mark.parametrize(
    ("mode", "message"),
    [("no_frames", "no frames"), ("frozen", "frozen"), ("black", "black frame")],
)
async def test_fault_latches_recovers_and_clears_on_reset(sim_camera, mode, message):
    cam, source, events = sim_camera
    source.mode = mode
    await until(lambda: cam.state == DeviceState.FAULTED)
    assert message in (cam.fault or "")
    assert any(e.state == DeviceState.FAULTED and message in (e.fault or "") for e in events)
    with pytest.raises(NotReady):
        await cam.wait_frame(time.monotonic(), 0.5)

    # Good frames again: the connection comes back, but the fault stays latched.
    source.mode = "ok"
    await until(lambda: cam.connected, timeout=5.0)
    await asyncio.sleep(0.3)
    assert cam.connected and cam.state == DeviceState.FAULTED
    assert message in (cam.fault or "")

    await cam.reset()
    await until(lambda: cam.state == DeviceState.READY)
    assert cam.fault is None
    f = await cam.wait_frame(time.monotonic(), 1.0)
    assert f.image.mean() > 50


async def test_a_waiter_learns_of_a_fault_at_once(sim_camera):
    cam, source, _ = sim_camera
    source.mode = "black"
    t0 = time.monotonic()
    with pytest.raises(NotReady):
        # Frames keep coming (black), so the waiter is woken by the fault, not a timeout.
        while True:
            await cam.wait_frame(time.monotonic(), 5.0)
    assert time.monotonic() - t0 < 2.0


async def test_a_bad_frame_latches_the_fault_before_any_waiter_gets_it(sim_camera):
    # A grasp waiting for a look must see the fault, not the black or frozen frame: the latch
    # is set where the frame is checked, not at the next poll.
    cam, source, _ = sim_camera
    got: list[float] = []
    source.mode = "black"
    with pytest.raises(NotReady):
        while True:
            frame = await cam.wait_frame(time.monotonic(), 5.0)
            got.append(float(frame.image.mean()))
    assert all(m > 50 for m in got), got  # every frame handed out was a good one
    assert "black frame" in (cam.fault or "")


async def test_a_reset_starts_the_count_of_identical_frames_afresh():
    # A frozen run counted before a reset must not be finished by one more identical frame
    # grabbed before the cause was cleared (seen once in the fault matrix: "frozen: 13").
    cam = InProcessCamera("camera_left", config(frozen_after=10), EventBus(), FakeSource())
    img = np.full((H, W), 120, np.uint8)

    def push(same: bool) -> None:
        cam._push(cam._session, Grab(img, 120.0, same), time.monotonic())

    for k in range(12):
        push(k > 0)
    assert "frozen" in (cam.fault or "")
    await cam.reset()
    assert cam.fault is None
    push(True)  # the last frozen frame, grabbed before the clear
    assert cam.fault is None
    for _ in range(9):
        push(True)  # still frozen after the reset: found again, as a fresh run
    assert "frozen: 10 identical" in (cam.fault or "")


async def test_a_source_that_raises_is_a_camera_without_frames():
    def broken() -> np.ndarray:
        raise RuntimeError("renderer crashed")

    cam = InProcessCamera("camera_left", config(), EventBus(), broken)
    await cam.start()
    try:
        await until(lambda: cam.state == DeviceState.FAULTED)
        assert "no frames" in (cam.fault or "")
    finally:
        await cam.close()
    assert cam.state == DeviceState.DISCONNECTED


# -- OpenCV ---------------------------------------------------------------------------------


def write_clip(path: Path, n: int = 12) -> list[np.ndarray]:
    rng = np.random.default_rng(2)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 25.0, (W, H))
    assert writer.isOpened()
    frames = [cv2.cvtColor(noisy(rng), cv2.COLOR_GRAY2BGR) for _ in range(n)]
    for f in frames:
        writer.write(f)
    writer.release()
    return frames


async def test_opencv_camera_replays_a_video_file_in_a_loop(tmp_path):
    clip = tmp_path / "clip.avi"
    write_clip(clip, n=6)
    cam = OpenCvCamera(
        "camera_left", config(source=str(clip), fps=50.0, frame_timeout_s=2.0), EventBus()
    )
    await cam.start()
    try:
        await until(lambda: cam.state == DeviceState.READY)
        # More frames than the clip holds: the file replays like a camera that never ends.
        await until(lambda: cam.latest() is not None and cam.latest().seq > 10)  # type: ignore[union-attr]
        f = cam.latest()
        assert f is not None
        assert f.image.shape == (H, W) and f.image.dtype == np.uint8
        after = time.monotonic()
        assert (await cam.wait_frame(after, 1.0)).t_exposure > after
        assert cam.fault is None
    finally:
        await cam.close()


async def test_opencv_camera_that_cannot_open_latches(tmp_path):
    cam = OpenCvCamera("camera_left", config(source=str(tmp_path / "missing.avi")), EventBus())
    await cam.start()
    try:
        await until(lambda: cam.state == DeviceState.FAULTED)
        assert "cannot open" in (cam.fault or "")
    finally:
        await cam.close()


async def mjpeg_server(stop: asyncio.Event) -> tuple[web.AppRunner, str]:
    rng = np.random.default_rng(3)

    async def stream(request: web.Request) -> web.StreamResponse:
        resp = web.StreamResponse(
            headers={"Content-Type": "multipart/x-mixed-replace; boundary=frame"}
        )
        await resp.prepare(request)
        while not stop.is_set():
            ok, jpeg = cv2.imencode(".jpg", noisy(rng))
            assert ok
            data = jpeg.tobytes()
            head = f"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: {len(data)}\r\n\r\n"
            await resp.write(head.encode() + data + b"\r\n")
            await asyncio.sleep(0.02)
        return resp

    app = web.Application()
    app.router.add_get("/stream.mjpg", stream)
    runner = web.AppRunner(app)
    await runner.setup()
    site = web.TCPSite(runner, "127.0.0.1", 0)
    await site.start()
    port = site._server.sockets[0].getsockname()[1]  # type: ignore[union-attr]
    return runner, f"http://127.0.0.1:{port}/stream.mjpg"


async def test_opencv_camera_reads_an_mjpeg_http_stream():
    stop = asyncio.Event()
    runner, url = await mjpeg_server(stop)
    cam = OpenCvCamera("camera_left", config(source=url, fps=25.0, frame_timeout_s=1.0), EventBus())
    await cam.start()
    try:
        await until(lambda: cam.state == DeviceState.READY, timeout=10.0)
        await until(lambda: cam.latest() is not None and cam.latest().seq > 5)  # type: ignore[union-attr]
        f = cam.latest()
        assert f is not None and f.image.shape == (H, W)
        after = time.monotonic()
        assert (await cam.wait_frame(after, 2.0)).t_exposure > after
        # The stream stops: no frames, a latched fault.
        stop.set()
        await until(lambda: cam.state == DeviceState.FAULTED, timeout=10.0)
        assert "no frames" in (cam.fault or "")
    finally:
        await cam.close()
        await runner.cleanup()


async def test_in_process_camera_on_the_sim_rig_sees_its_camera_faults():
    sim = pytest.importorskip("server.sim.rig")
    rig = sim.SimRig(seed=0)
    cam = InProcessCamera(
        "camera_left",
        config(fps=50.0, frame_timeout_s=0.5),
        EventBus(),
        lambda: rig.camera_frame("left"),
    )
    await cam.start()
    try:
        await until(lambda: cam.state == DeviceState.READY)
        f = cam.latest()
        assert f is not None and f.image.shape == (576, 768)
        for mode, message in [("frozen", "frozen"), ("black", "black"), ("no_frames", "no frames")]:
            rig.set_fault("camera_left", mode)
            await until(lambda: cam.state == DeviceState.FAULTED)
            assert message in (cam.fault or "")
            rig.clear_faults()
            await until(lambda: cam.connected)
            await cam.reset()
            await until(lambda: cam.state == DeviceState.READY)
    finally:
        await cam.close()


async def test_on_demand_a_frame_is_rendered_when_a_look_asks_and_only_then() -> None:
    calls = 0
    source = FakeSource()

    def counted() -> np.ndarray | None:
        nonlocal calls
        calls += 1
        return source()

    cam = InProcessCamera("camera_left", config(on_demand=True), EventBus(), counted)
    await cam.start()
    try:
        await until(lambda: cam.state == DeviceState.READY)
        await asyncio.sleep(0.2)  # ten polls: none renders a frame, none finds silence a fault
        assert calls == 1 and cam.fault is None  # the first frame, which proved the source
        t = time.monotonic()
        frames = [await cam.wait_frame(after=t, timeout=1.0) for _ in range(3)]
        assert calls == 4
        assert all(f.t_exposure > t for f in frames)
        assert len({f.seq for f in frames}) == 3
        source.mode = "black"
        with pytest.raises(NotReady, match="black"):
            await cam.wait_frame(after=time.monotonic(), timeout=1.0)
        assert cam.state == DeviceState.FAULTED
    finally:
        await cam.close()
