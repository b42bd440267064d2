"""The supervisor (with fake devices), the API over it, and `graspd serve` on the sim rig."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from conftest import until

from server.api.app import make_app
from server.daemon import supervisor as supervisor_module
from server.daemon.config import DaemonConfig
from server.daemon.supervisor import EVENT_LOG_SIZE, Supervisor
from server.devices.base import Device
from server.devices.errors import DeviceTimeout, NotReady
from server.devices.events import DeviceState, EventBus, StateEvent

ROOT = Path(__file__).resolve().parents[1]


class FakeDevice(Device):
    """A device that needs no port: counts its halts and homings, faults on demand."""

    def __init__(self, name: str, bus: EventBus, kind: str = "fake", halt_s: float = 0.0):
        super().__init__(name, bus, poll_interval_s=0.01)
        self.kind = kind
        self.halt_s = halt_s
        self.halts = 0
        self.homings = 0
        self.fail_poll: str | None = None

    async def _connect(self) -> None:
        pass

    async def _disconnect(self) -> None:
        pass

    async def _home(self) -> None:
        self.homings += 1

    async def _poll(self) -> bool:
        if self.fail_poll:
            raise DeviceTimeout(self.fail_poll)
        return False

    async def _halt(self) -> None:
        self.halts += 1
        await asyncio.sleep(self.halt_s)

    def position(self) -> dict[str, Any]:
        return {"x_mm": 1.5}


def rig(halt_s: float = 0.0) -> tuple[Supervisor, dict[str, FakeDevice]]:
    bus = EventBus()
    devices = {
        n: FakeDevice(n, bus, kind="camera" if n.startswith("camera") else "fake", halt_s=halt_s)
        for n in ("ptu_left", "ptu_right", "stand", "arm", "camera_left", "camera_right")
    }
    return Supervisor(DaemonConfig(), devices=devices.values(), bus=bus), devices


@pytest.fixture
async def supervised():
    sup, devices = rig()
    await sup.start()
    await until(lambda: all(d.state == DeviceState.READY for d in devices.values()))
    yield sup, devices
    await sup.close()


async def test_snapshot_shape(supervised):
    sup, _ = supervised
    snap = sup.snapshot()
    assert snap["ready"] is True
    assert snap["estop"] == {"latched": False}
    assert list(snap["devices"]) == [
        "ptu_left",
        "ptu_right",
        "stand",
        "arm",
        "camera_left",
        "camera_right",
    ]
    arm = snap["devices"]["arm"]
    assert arm["state"] == "ready" and arm["position"] == {"x_mm": 1.5}
    assert arm["fault"] is None and arm["last_fault"] is None
    assert set(arm) >= {"name", "kind", "connected", "homed", "info"}
    json.dumps(snap)  # plain JSON


async def test_a_faulting_device_halts_every_other(supervised):
    sup, devices = supervised
    devices["stand"].fail_poll = "no reply to b'@0P' within 2.0 s"
    others = [d for n, d in devices.items() if n != "stand"]
    await until(lambda: all(d.halts >= 1 for d in others))
    assert devices["stand"].state == DeviceState.FAULTED
    last = sup.snapshot()["devices"]["stand"]["last_fault"]
    assert last["message"] == "no reply to b'@0P' within 2.0 s"
    assert any(e.device == "stand" and e.state == DeviceState.FAULTED for e in sup.events())
    # The others were only halted, not latched.
    assert all(d.state == DeviceState.READY for d in others)

    # The fault stays in last_fault after the reset clears it.
    devices["stand"].fail_poll = None
    await sup.reset()
    await until(lambda: devices["stand"].state == DeviceState.READY)
    snap = sup.snapshot()["devices"]["stand"]
    assert snap["fault"] is None and snap["last_fault"]["message"].startswith("no reply")


async def test_heard_from_waits_for_a_fresh_answer_or_the_fault(supervised):
    """``heard_from(since)``: True once a poll begun at or after ``since`` was answered; a
    device gone quiet gives False as its fault latches, not after the whole wait."""
    _, devices = supervised
    since = time.monotonic()
    assert await devices["arm"].heard_from(since, timeout_s=2.0)
    assert devices["arm"].polled_at >= since
    devices["stand"].fail_poll = "no reply to b'@0P' within 2.0 s"
    t0 = time.monotonic()
    assert not await devices["stand"].heard_from(time.monotonic(), timeout_s=5.0)
    assert time.monotonic() - t0 < 2.0 and devices["stand"].fault is not None
    # No answer within the wait (none can be begun a minute from now): only as long as asked.
    t0 = time.monotonic()
    assert not await devices["arm"].heard_from(time.monotonic() + 60, timeout_s=0.2)
    assert 0.2 <= time.monotonic() - t0 < 1.0 and devices["arm"].fault is None


async def test_emergency_stop_halts_all_at_once_and_latches_until_reset():
    sup, devices = rig(halt_s=0.3)
    await sup.start()
    try:
        await until(lambda: all(d.state == DeviceState.READY for d in devices.values()))
        t0 = time.monotonic()
        await sup.emergency_stop("operator")
        # Six halts of 0.3 s each, concurrently.
        assert time.monotonic() - t0 < 1.0
        assert all(d.halts >= 1 for d in devices.values())
        movers = [d for d in devices.values() if d.kind != "camera"]
        assert all(d.state == DeviceState.FAULTED for d in movers)
        assert all("emergency stop" in (d.fault or "") for d in movers)
        # Cameras keep running: the view stays useful during a stop.
        assert devices["camera_left"].state == DeviceState.READY
        snap = sup.snapshot()
        assert snap["estop"]["latched"] and snap["estop"]["reason"] == "operator"
        assert snap["ready"] is False
        with pytest.raises(NotReady):
            sup.require_clear()
        with pytest.raises(NotReady):
            devices["arm"].require_ready()
        # Still latched a while later: nothing clears it but reset.
        await asyncio.sleep(0.2)
        assert sup.estopped and devices["arm"].state == DeviceState.FAULTED

        await sup.reset()
        await until(lambda: all(d.state == DeviceState.READY for d in devices.values()))
        assert not sup.estopped and sup.snapshot()["ready"]
        devices["arm"].require_ready()
    finally:
        await sup.close()


async def test_home_rehomes_every_moving_device(supervised):
    sup, devices = supervised
    before = {n: d.homings for n, d in devices.items()}
    await asyncio.wait_for(sup.home(), 5.0)
    assert all(devices[n].homings == before[n] + 1 for n in ("ptu_left", "stand", "arm"))
    assert devices["camera_left"].homings == before["camera_left"]
    await sup.emergency_stop()
    with pytest.raises(NotReady):
        await sup.home()


async def test_the_event_log_keeps_the_last_events(supervised):
    sup, _ = supervised
    for i in range(EVENT_LOG_SIZE + 20):
        sup.bus.publish(StateEvent(f"d{i}", DeviceState.READY, DeviceState.MOVING))
    events = sup.events()
    assert len(events) == EVENT_LOG_SIZE
    assert events[-1].device == f"d{EVENT_LOG_SIZE + 19}"
    assert sup.events(since=events[-1].time + 1) == []


async def test_background_tasks_restart_after_a_crash_and_stop_on_close(monkeypatch):
    monkeypatch.setattr(supervisor_module, "TASK_BACKOFF_S", (0.01, 0.05))
    sup, _ = rig()
    runs = {"crashy": 0, "steady": 0}
    cancelled = asyncio.Event()

    async def crashy() -> None:
        runs["crashy"] += 1
        raise RuntimeError("loop bug")

    async def steady() -> None:
        runs["steady"] += 1
        try:
            await asyncio.sleep(3600)
        except asyncio.CancelledError:
            cancelled.set()
            raise

    sup.add_task("crashy", crashy)
    await asyncio.sleep(0.05)
    assert runs["crashy"] == 0  # not before the daemon starts
    await sup.start()
    sup.add_task("steady", steady)  # added while running: starts at once
    await until(lambda: runs["crashy"] >= 3 and runs["steady"] == 1)
    tasks = sup.snapshot()["tasks"]
    assert tasks["crashy"]["restarts"] >= 2
    assert tasks["crashy"]["last_error"] == "RuntimeError: loop bug"
    assert tasks["steady"]["state"] == "running"
    with pytest.raises(ValueError):
        sup.add_task("steady", steady)
    await sup.close()
    assert cancelled.is_set()


async def test_the_state_endpoint_serves_the_snapshot(supervised, aiohttp_client):
    sup, _ = supervised
    client = await aiohttp_client(make_app(sup))
    resp = await client.get("/api/v1/state")
    assert resp.status == 200
    body = await resp.json()
    assert body["devices"]["arm"]["state"] == "ready"
    resp = await client.get("/api/v1/events")
    assert resp.status == 200 and "events" in await resp.json()


async def test_a_token_guards_the_api(supervised, aiohttp_client):
    sup, _ = supervised
    client = await aiohttp_client(make_app(sup, token="s3cret"))
    assert (await client.get("/api/v1/state")).status == 200  # reads stay open
    assert (await client.post("/api/v1/grasp/cancel")).status == 401
    bad = await client.get("/api/v1/state", headers={"Authorization": "Bearer nope"})
    assert bad.status == 401
    good = await client.post("/api/v1/grasp/cancel", headers={"Authorization": "Bearer s3cret"})
    assert good.status == 200


# -- the daemon on the embedded simulated rig ----------------------------------------------------


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def get_state(port: int) -> dict[str, Any] | None:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/v1/state", timeout=2) as r:
            return json.loads(r.read())
    except OSError:
        return None


def all_up(state: dict[str, Any] | None) -> bool:
    if state is None:
        return False
    devices = state["devices"]
    cameras = [d for d in devices.values() if d["kind"] == "camera"]
    return (
        len(devices) == 6
        and all(d["state"] == "ready" for d in devices.values())
        and len(cameras) == 2
        and all(c["frames"]["seq"] > 0 and c["frames"]["width"] == 768 for c in cameras)
    )


def serve(tmp_path: Path, *args: str) -> tuple[subprocess.Popen[str], int]:
    port = free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "server", "serve", "--port", str(port), *args]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path
    )
    return proc, port


def poll_until(
    proc: subprocess.Popen[str], port: int, cond: Callable[[dict[str, Any] | None], bool]
) -> dict[str, Any]:
    deadline = time.monotonic() + 60
    state = None
    while not cond(state):
        assert proc.poll() is None, proc.communicate()[1]
        assert time.monotonic() < deadline, f"not there in time: {state}"
        time.sleep(0.2)
        state = get_state(port)
    assert state is not None
    return state


def stop(proc: subprocess.Popen[str], sig: int) -> str:
    try:
        proc.send_signal(sig)
        _, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, stderr
    return stderr


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_serve_runs_the_embedded_sim_rig_and_stops_cleanly_on_a_signal(tmp_path, sig):
    pytest.importorskip("server.sim.rig")
    # The embedded rig, ten times faster than real time so that homing takes no while.
    config = tmp_path / "sim.toml"
    config.write_text("[rig]\nsimulated = true\ntime_scale = 0.1\n")
    proc, port = serve(tmp_path, "--config", str(config))
    state = poll_until(proc, port, all_up)
    assert state["simulated"] and not state["estop"]["latched"] and state["ready"]
    stderr = stop(proc, sig)
    assert "device=arm state=ready" in stderr
    assert "event=stopping" in stderr and "event=closed" in stderr
    assert "device=arm state=disconnected" in stderr


def test_serve_without_a_config_is_the_embedded_sim_rig(tmp_path):
    pytest.importorskip("server.sim.rig")

    def cameras_up(state: dict[str, Any] | None) -> bool:
        if state is None:
            return False
        cams = [d for d in state["devices"].values() if d["kind"] == "camera"]
        return len(cams) == 2 and all(c["frames"]["seq"] > 0 for c in cams)

    proc, port = serve(tmp_path)
    state = poll_until(proc, port, cameras_up)
    assert state["simulated"] and len(state["devices"]) == 6
    stop(proc, signal.SIGTERM)
