"""The e-stop under attack (issue 14, item 6): how long from ``POST stop`` to every unit halted
while hostile clients load the daemon at once:

- JSON-RPC batches of 4000 ``state.get``, sent as fast as the websocket takes them, from a
  page on another origin and from a local program;
- 1000 TCP connections that never finish their headers (opened again when closed);
- 500 websocket clients subscribed to every topic.

The daemon (embedded rig at real speed) serves its API on 127.0.0.1 with the file-descriptor
limit most Linux systems give a process (1024 soft), the attacker runs in a process of its own.
Each run starts long moves on all four units, posts the stop from a thread of its own over a
fresh connection, and a watcher thread takes the first instant no simulated unit moves.
"""

from __future__ import annotations

import asyncio
import contextlib
import http.client
import json
import os
import resource
import subprocess
import sys
import threading
import time
from typing import Any
from urllib.parse import urlsplit

import pytest
from attack_support import ATTACKER
from conftest import until
from reliability_support import (
    daemon,
    emulators_moving,
    percentile,
    ready,
    record,
    rig_config,
    serve_api,
)

pytestmark = pytest.mark.slow  # `make test-fast` leaves this file out

TOKEN = "reliability-token"
ATTACK = {"idle": 1000, "watchers": 500, "batchers": 8, "batch": 4000, "reopen_s": 0.2,
          "ramp_s": 4.0, "max_s": 240.0,
          **json.loads(os.environ.get("GRASPD_ATTACK", "{}"))}  # fmt: skip
"""The attack; ``GRASPD_ATTACK`` (JSON) changes parts of it, to measure one at a time."""
RUNS = 100
"""Enough for a p99 that is not simply the worst run."""
STOP_TIMEOUT_S = 10.0
BUDGET_S = 90.0
"""The measuring stops after this long, whatever it has (the unmodified daemon is slow)."""
P99_BOUND_S = 0.100
FD_SOFT_LIMIT = int(os.environ.get("GRASPD_ATTACK_FD_LIMIT", "1024"))
"""The usual soft limit; the variable changes it (to measure the other attacks alone)."""


class StopWatch(threading.Thread):
    """From a thread of its own (the loop is busy): the first instant no unit moves."""

    def __init__(self, rig: Any, start_at: float) -> None:
        super().__init__(daemon=True)
        self.rig, self.start_at = rig, start_at
        self.stopped_at: float | None = None

    def run(self) -> None:
        deadline = self.start_at + STOP_TIMEOUT_S
        while time.perf_counter() < deadline:
            if not emulators_moving(self.rig):
                self.stopped_at = time.perf_counter()
                return
            time.sleep(0.001)  # 1 ms resolution; a busier poll takes the GIL from the loop


def post_stop(base: str, reason: str) -> tuple[int | None, float]:
    """``POST stop`` over a new connection: (status or None on failure, when it answered)."""
    url = urlsplit(base)
    conn = http.client.HTTPConnection(url.hostname, url.port, timeout=STOP_TIMEOUT_S)
    try:
        body = json.dumps({"reason": reason})
        headers = {"Authorization": f"Bearer {TOKEN}", "Content-Type": "application/json"}
        conn.request("POST", "/api/v1/stop", body, headers)
        status = conn.getresponse().status
    except OSError:
        status = None
    finally:
        conn.close()
    return status, time.perf_counter()


async def tick(late_ms: list[float], period_s: float = 0.010) -> None:
    """How late a 10 ms sleep on the daemon's loop wakes: the loop's own responsiveness."""
    loop = asyncio.get_running_loop()
    while True:
        t = loop.time()
        await asyncio.sleep(period_s)
        late_ms.append((loop.time() - t - period_s) * 1000)


def open_fds() -> int:
    try:
        return len(os.listdir("/proc/self/fd"))
    except OSError:  # no descriptor left to list them with
        return FD_SOFT_LIMIT


@pytest.mark.timeout(BUDGET_S + 120)
async def test_estop_latency_under_attack() -> None:
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    async with daemon(rig_config(1.0), vergence=False) as (sup, ctl):
        rig = sup.rig
        assert rig is not None
        # The limit the daemon starts under (it raises the soft one itself, as graspd would).
        resource.setrlimit(resource.RLIMIT_NOFILE, (min(FD_SOFT_LIMIT, hard), hard))
        runner, base = await serve_api(sup, ctl, TOKEN)
        loop = asyncio.get_running_loop()
        proc: subprocess.Popen[str] | None = None
        stop_s: list[float] = []
        reply_s: list[float] = []
        failed = 0
        fds_max = 0
        runs = 0
        try:
            url = urlsplit(base)
            proc = subprocess.Popen(
                [sys.executable, "-c", ATTACKER, str(url.hostname), str(url.port),
                 json.dumps(ATTACK)],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
            )  # fmt: skip
            assert proc.stdout is not None and proc.stdin is not None
            line = await loop.run_in_executor(None, proc.stdout.readline)
            assert line.startswith("ready"), (line, proc.stderr.read() if proc.stderr else "")
            d: Any = sup.devices
            late_ms: list[float] = []
            ticker = asyncio.create_task(tick(late_ms))
            began = time.monotonic()
            while len(reply_s) + failed < RUNS and time.monotonic() - began < BUDGET_S:
                runs += 1
                k = 1 if runs % 2 else -1
                moves = [  # long moves: each takes a second or more at real speed
                    asyncio.create_task(d["arm"].move_to(280.0, 120.0 * k, 185.0 + 65.0 * k)),
                    asyncio.create_task(d["ptu_left"].move_to(0.8 * k, -0.3)),
                    asyncio.create_task(d["ptu_right"].move_to(-0.8 * k, -0.3)),
                    asyncio.create_task(d["stand"].move_to(height_mm=100.0 + 100.0 * k)),
                ]
                with contextlib.suppress(AssertionError):
                    await until(lambda: len(emulators_moving(rig)) == 4, 5, "every unit moving")
                fds_max = max(fds_max, open_fds())
                # Stopped whether or not all four got going (an overloaded daemon may not
                # get them going): the reply counts either way, the halt only if all moved.
                counted = len(emulators_moving(rig)) == 4
                t0 = time.perf_counter()
                watch = StopWatch(rig, t0)
                watch.start()
                status, t_reply = await loop.run_in_executor(None, post_stop, base, f"run {runs}")
                await loop.run_in_executor(None, watch.join, STOP_TIMEOUT_S + 1)
                if status != 200 or watch.stopped_at is None:
                    failed += 1
                else:
                    reply_s.append(t_reply - t0)
                    if counted:
                        stop_s.append(watch.stopped_at - t0)
                await sup.emergency_stop("between runs")  # whatever happened, all halted
                await asyncio.gather(*moves, return_exceptions=True)
                with contextlib.suppress(Exception):  # the unmodified daemon runs out of fds
                    await sup.reset()
                with contextlib.suppress(AssertionError):
                    await ready(sup, 20)
            ticker.cancel()
            proc.stdin.write("stop\n")
            proc.stdin.flush()
            out, err = await loop.run_in_executor(None, proc.communicate, None, 30)
            lines = out.strip().splitlines()
            stats = json.loads(lines[-1]) if lines else {"stderr": err[-2000:]}
        finally:
            resource.setrlimit(resource.RLIMIT_NOFILE, (soft, hard))
            if proc is not None and proc.poll() is None:
                proc.kill()
                proc.communicate()
            await runner.cleanup()
        row = {
            "stops": len(reply_s) + failed,
            "stop_failed_or_over_10s": failed,
            "halts_timed": len(stop_s),
            "p50_ms": round(percentile(stop_s, 50) * 1000, 1) if stop_s else None,
            "p99_ms": round(percentile(stop_s, 99) * 1000, 1) if stop_s else None,
            "max_ms": round(max(stop_s) * 1000, 1) if stop_s else None,
            "reply_p50_ms": round(percentile(reply_s, 50) * 1000, 1) if reply_s else None,
            "reply_p99_ms": round(percentile(reply_s, 99) * 1000, 1) if reply_s else None,
            "loop_late_p50_ms": round(percentile(late_ms, 50), 1),
            "loop_late_p99_ms": round(percentile(late_ms, 99), 1),
            "loop_late_max_ms": round(max(late_ms), 1),  # a stall of seconds is one tick
            "daemon_fds_max": fds_max,
            **{f"attacker_{k}": v for k, v in stats.items()},
        }
        record("attack", row)
        print("halts_ms", [round(s * 1000) for s in stop_s])
        print(json.dumps(row, indent=1))
        assert failed == 0, row
        assert len(stop_s) >= RUNS // 2, row
        assert percentile(stop_s, 99) <= P99_BOUND_S, row
