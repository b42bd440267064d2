"""Load: 50 websocket clients and 10 MJPEG viewers at once while a grasp runs.

The daemon (embedded rig at time_scale 0.1, so that a grasp lasts a few seconds) serves its
API on a port of 127.0.0.1; the clients run in a process of their own, as real clients would,
so that their work is not counted as the daemon's. The grasp must still succeed, and the
daemon's event loop must stay prompt: a 10 ms ticker task on it measures the loop's period
jitter (how late each tick comes), with and without the load, and so do the cameras' 25 fps
grab loops (the interval between frames).
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import time
from typing import Any

import pytest
from reliability_support import daemon, percentile, record, rig_config, serve_api

from server.control.grasp import Outcome

WS_CLIENTS = 50
VIEWERS = 10
TICK_S = 0.010
WINDOW_S = 6.0
"""Each measurement: a grasp, and the load going on until this many seconds have passed."""
pytestmark = pytest.mark.slow  # `make test-fast` leaves this file out

JITTER_P99_MS = 10.0
"""The issue's bound on the loop period's jitter at p99, under the load."""

CLIENTS = r"""
import asyncio, json, sys, time
import aiohttp

base, n_ws, n_mjpeg = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
stats = {"ws_messages": [0] * n_ws, "ws_closed_early": 0, "mjpeg_frames": [0] * n_mjpeg,
         "mjpeg_bytes": 0, "errors": []}
stop = asyncio.Event()

async def ws_client(session, i, ready):
    try:
        async with session.ws_connect(base + "/api/v1/ws") as ws:
            await ws.send_json({"jsonrpc": "2.0", "id": 1, "method": "subscribe",
                                "params": {"topics": ["state", "grasp", "events"]}})
            ready.release()
            while not stop.is_set():
                try:
                    msg = await ws.receive(timeout=0.5)
                except asyncio.TimeoutError:
                    continue
                if msg.type != aiohttp.WSMsgType.TEXT:
                    stats["ws_closed_early"] += 1
                    return
                json.loads(msg.data)
                stats["ws_messages"][i] += 1
    except Exception as e:
        stats["errors"].append(f"ws {i}: {e!r}")
        ready.release()

async def viewer(session, i, ready):
    side = "left" if i % 2 else "right"
    try:
        async with session.get(f"{base}/api/v1/cameras/{side}/stream") as resp:
            ready.release()
            async for chunk in resp.content.iter_any():
                stats["mjpeg_bytes"] += len(chunk)
                stats["mjpeg_frames"][i] += chunk.count(b"Content-Type: image/jpeg")
                if stop.is_set():
                    return
    except Exception as e:
        stats["errors"].append(f"mjpeg {i}: {e!r}")
        ready.release()

async def main():
    ready = asyncio.Semaphore(0)
    limits = aiohttp.TCPConnector(limit=0)
    async with aiohttp.ClientSession(connector=limits) as session:
        tasks = [asyncio.create_task(ws_client(session, i, ready)) for i in range(n_ws)]
        tasks += [asyncio.create_task(viewer(session, i, ready)) for i in range(n_mjpeg)]
        for _ in tasks:
            await ready.acquire()
        await asyncio.sleep(1.0)  # snapshots sent, streams flowing
        print("ready", flush=True)
        loop = asyncio.get_running_loop()
        await loop.run_in_executor(None, sys.stdin.readline)
        stop.set()
        if tasks:
            await asyncio.wait(tasks, timeout=5)
    print(json.dumps(stats), flush=True)

asyncio.run(main())
"""


class Ticker:
    """A 10 ms periodic task on the daemon's event loop: how late each tick comes."""

    def __init__(self) -> None:
        self.late_ms: list[float] = []
        self._task: asyncio.Task[None] | None = None

    async def _run(self) -> None:
        last = time.perf_counter()
        while True:
            await asyncio.sleep(TICK_S)
            now = time.perf_counter()
            self.late_ms.append((now - last - TICK_S) * 1000)
            last = now

    def start(self) -> None:
        self.late_ms.clear()
        self._task = asyncio.create_task(self._run())

    async def stop(self) -> list[float]:
        assert self._task is not None
        self._task.cancel()
        await asyncio.gather(self._task, return_exceptions=True)
        return list(self.late_ms)


class FrameIntervals:
    """The interval between consecutive frames of each camera (a fixed-rate 25 fps loop)."""

    def __init__(self, sup: Any) -> None:
        self.cams = [sup.devices["camera_left"], sup.devices["camera_right"]]
        self.intervals_ms: list[float] = []
        self._orig = [c._push for c in self.cams]
        self._last: dict[int, float] = {}
        for i, cam in enumerate(self.cams):

            def push(*args: Any, _i: int = i, _orig: Any = cam._push) -> None:
                now = time.perf_counter()
                if _i in self._last:
                    self.intervals_ms.append((now - self._last[_i]) * 1000)
                self._last[_i] = now
                _orig(*args)

            cam._push = push

    def reset(self) -> None:
        self.intervals_ms.clear()
        self._last.clear()

    def close(self) -> None:
        for cam in self.cams:
            del cam._push


def _figures(late_ms: list[float]) -> dict[str, float]:
    return {
        "ticks": len(late_ms),
        "p50_ms": round(percentile(late_ms, 50), 2),
        "p99_ms": round(percentile(late_ms, 99), 2),
        "max_ms": round(max(late_ms), 2),
    }


async def _grasp_with_ticker(sup: Any, ctl: Any, ticker: Ticker, frames: FrameIntervals) -> Any:
    assert sup.rig is not None
    # Let go of what the last grasp holds (a grasp with an object held is refused).
    await sup.devices["arm"].set_jaw(32.0)
    sup.rig.place_object(300.0, 0.0, 40.0)
    await sup.devices["arm"].move_to(250.0, 0.0, 200.0)
    frames.reset()
    ticker.start()
    t0 = time.monotonic()
    grasp = ctl.start_grasp()
    await asyncio.wait_for(ctl.wait(grasp.id), 90)
    took = time.monotonic() - t0
    # The grasp takes about 2 s; the window goes on to WINDOW_S (vergence running again), so
    # that a p99 rests on several hundred ticks.
    await asyncio.sleep(max(0.0, WINDOW_S - took))
    late = await ticker.stop()
    return grasp, took, late, list(frames.intervals_ms)


async def test_a_grasp_under_50_websocket_clients_and_10_mjpeg_viewers() -> None:
    async with daemon(rig_config(0.1, arm_move_timeout_s=10.0)) as (sup, ctl):
        runner, base = await serve_api(sup, ctl)
        ticker, frames = Ticker(), FrameIntervals(sup)
        proc: subprocess.Popen[str] | None = None
        try:
            # Unloaded first: the same grasp, for comparison.
            quiet, quiet_s, quiet_late, quiet_frames = await _grasp_with_ticker(
                sup, ctl, ticker, frames
            )
            assert quiet.outcome == Outcome.SUCCEEDED, quiet.reason

            proc = subprocess.Popen(
                [sys.executable, "-c", CLIENTS, base, str(WS_CLIENTS), str(VIEWERS)],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            )  # fmt: skip
            assert proc.stdout is not None and proc.stdin is not None
            line = await asyncio.get_running_loop().run_in_executor(None, proc.stdout.readline)
            assert line.strip() == "ready", (line, proc.stderr.read() if proc.stderr else "")
            clients = len(sup.snapshot())  # the daemon still answers
            assert clients

            loaded, loaded_s, loaded_late, loaded_frames = await _grasp_with_ticker(
                sup, ctl, ticker, frames
            )
            proc.stdin.write("stop\n")
            proc.stdin.flush()
            out, _ = await asyncio.get_running_loop().run_in_executor(
                None, proc.communicate, None, 30
            )
            stats = json.loads(out.strip().splitlines()[-1])
        finally:
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.communicate()
            frames.close()
            await runner.cleanup()

        q, ld = _figures(quiet_late), _figures(loaded_late)
        fq, fl = _figures(quiet_frames), _figures(loaded_frames)
        row = {
            "grasp_unloaded": f"{quiet.outcome}, {quiet_s:.1f} s, {len(quiet.repetitions)} reps",
            "grasp_loaded": f"{loaded.outcome}, {loaded_s:.1f} s, {len(loaded.repetitions)} reps",
            "tick_jitter_unloaded_p50/p99/max_ms": f"{q['p50_ms']}/{q['p99_ms']}/{q['max_ms']}",
            "tick_jitter_loaded_p50/p99/max_ms": f"{ld['p50_ms']}/{ld['p99_ms']}/{ld['max_ms']}",
            "ticks_loaded": ld["ticks"],
            "frame_interval_unloaded_p50/p99_ms": f"{fq['p50_ms']}/{fq['p99_ms']}",
            "frame_interval_loaded_p50/p99_ms": f"{fl['p50_ms']}/{fl['p99_ms']}",
            "ws_messages_min/total": f"{min(stats['ws_messages'])}/{sum(stats['ws_messages'])}",
            "mjpeg_frames_min/total": f"{min(stats['mjpeg_frames'])}/{sum(stats['mjpeg_frames'])}",
            "clients_dropped": stats["ws_closed_early"],
            "client_errors": len(stats["errors"]),
        }
        record("load", row)
        print(json.dumps(row, indent=1))

        assert loaded.outcome == Outcome.SUCCEEDED, loaded.reason
        assert not stats["errors"], stats["errors"][:5]
        assert stats["ws_closed_early"] == 0
        assert min(stats["ws_messages"]) > 10  # every client was served all along
        assert min(stats["mjpeg_frames"]) > 5
        # The bound. What it took on the 2-core machine (docs/reliability.md): the
        # embedded rig renders in a worker process, the renderer's own Python is lean, and
        # the telemetry computes one patch per group of like subscriptions, not per client.
        assert ld["p99_ms"] < JITTER_P99_MS, ld
