"""Helpers for the reliability, fuzz and load tests (no tests here).

- ``rig_config`` / ``Daemon``: the embedded simulated rig under a Supervisor and a
  ControlService, with short command timeouts so that a dead device is found out in about a
  second (the default timeouts are for real hardware).
- ``LoopThread``: a daemon on an event loop of its own thread, for the sync test bodies that
  hypothesis and schemathesis need.
- ``sent_commands`` / ``motion_commands``: what the drivers actually wrote (``tx_log``).
- ``record``: rows for docs/reliability.md. Tests append them to the JSON file named by
  ``GRASPD_RELIABILITY_JSON`` (nothing is written when it is unset); run this module to print
  the tables from that file::

      GRASPD_RELIABILITY_JSON=/tmp/rel.json .venv/bin/pytest tests/test_reliability_*.py \
          tests/test_fuzz_*.py tests/test_load.py
      .venv/bin/python tests/reliability_support.py /tmp/rel.json
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import fcntl
import json
import math
import os
import re
import sys
import threading
import time
from collections.abc import AsyncIterator, Coroutine, Iterable
from pathlib import Path
from typing import Any, TypeVar

from conftest import wait_ready
from rig_support import embedded_daemon

from server.daemon.config import DaemonConfig
from server.daemon.control import ControlService
from server.daemon.supervisor import Supervisor
from server.devices.events import DeviceState

T = TypeVar("T")

# docs/rig.md's limits, not what the drivers learnt: a check must not trust the code it checks.
PAN = (-3090, 3090)
"""Pan positions, PN..PX."""
TILT = (-907, 604)
"""Tilt positions, TN..TX."""
STAND_STEPS = (31500, 31500, 80000)
"""Each stand axis's travel in steps (315, 315 and 800 mm)."""
JAW_MM = (0.0, 32.0)
SERIAL = ("ptu_left", "ptu_right", "stand", "arm")
CAMERAS = ("camera_left", "camera_right")
MOVERS = SERIAL
REPORT_ENV = "GRASPD_RELIABILITY_JSON"

# -- the daemon ----------------------------------------------------------------------------------


def rig_config(
    time_scale: float = 0.0, *, timeout_s: float = 1.0, arm_move_timeout_s: float = 3.0
) -> DaemonConfig:
    """The embedded rig with command timeouts of ``timeout_s`` (2 s by default in the config)."""
    cfg = DaemonConfig()
    cfg.rig.time_scale = time_scale
    d = cfg.devices
    for name in d:
        d[name] = dataclasses.replace(d[name], timeout_s=timeout_s)
    d["arm"] = dataclasses.replace(d["arm"], move_timeout_s=arm_move_timeout_s)
    c = cfg.cameras
    c.left = dataclasses.replace(c.left, frame_timeout_s=timeout_s)
    c.right = dataclasses.replace(c.right, frame_timeout_s=timeout_s)
    return cfg


async def ready(sup: Supervisor, timeout: float = 30.0) -> float:
    return await wait_ready(sup, timeout)


@contextlib.asynccontextmanager
async def daemon(
    config: DaemonConfig | None = None, *, vergence: bool = True
) -> AsyncIterator[tuple[Supervisor, ControlService]]:
    cfg = config or rig_config()
    cfg.control.vergence_at_start = vergence
    async with embedded_daemon(cfg) as (sup, ctl):
        yield sup, ctl


class LoopThread:
    """An event loop in a thread of its own; ``run`` a coroutine on it from a sync test."""

    def __init__(self) -> None:
        self.loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self._thread.start()

    def run(self, coro: Coroutine[Any, Any, T], timeout: float = 60.0) -> T:
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    def close(self) -> None:
        async def drain() -> None:
            tasks = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

        with contextlib.suppress(Exception):
            self.run(drain(), 10)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self._thread.join(10)
        self.loop.close()


class BackgroundDaemon:
    """``daemon()`` kept open on a ``LoopThread`` (for hypothesis and schemathesis)."""

    def __init__(self, config: DaemonConfig | None = None, *, vergence: bool = True) -> None:
        self.thread = LoopThread()
        self._cm = daemon(config, vergence=vergence)
        self.sup, self.ctl = self.thread.run(self._cm.__aenter__())

    def run(self, coro: Coroutine[Any, Any, T], timeout: float = 60.0) -> T:
        return self.thread.run(coro, timeout)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.thread.run(self._cm.__aexit__(None, None, None), 30)
        self.thread.close()


async def serve_api(
    sup: Supervisor, ctl: ControlService, token: str | None = "reliability-token"
) -> tuple[Any, str]:
    """The daemon's API on a free port of 127.0.0.1: (runner, base URL). ``runner.cleanup()``."""
    from server.api import listen
    from server.api.app import make_app
    from server.api.settings import ApiSettings

    app = make_app(sup, control=ctl, settings=ApiSettings(token=token))
    runner, site, _ = await listen.start(app, "127.0.0.1", 0)
    port = site._server.sockets[0].getsockname()[1]  # type: ignore[union-attr]
    return runner, f"http://127.0.0.1:{port}"


# -- what went out on the wire -------------------------------------------------------------------


def tx_logs(sup: Supervisor) -> dict[str, list[bytes]]:
    return {name: sup.devices[name].line.tx_log for name in SERIAL}  # type: ignore[attr-defined]


class TxRecorder:
    """Every command each driver writes from now on (tx_log itself keeps only 200), and
    when each exchange was answered."""

    def __init__(self, sup: Supervisor) -> None:
        self.sent: dict[str, list[tuple[float, bytes]]] = {name: [] for name in SERIAL}
        self.answered: dict[str, list[tuple[float, float]]] = {name: [] for name in SERIAL}
        """(started, ended) of every exchange that got its reply."""
        self._lines = {name: sup.devices[name].line for name in SERIAL}  # type: ignore[attr-defined]
        for name, line in self._lines.items():
            send, transact = line._send, line.transact

            def logged_send(payload: bytes, _name: str = name, _send: Any = send) -> None:
                _send(payload)  # raises before logging if the write fails, as tx_log does
                self.sent[_name].append((time.monotonic(), payload))

            async def timed_transact(
                payload: bytes, read: Any, timeout: float | None = None,
                _name: str = name, _transact: Any = transact, **kw: Any,
            ) -> Any:  # fmt: skip
                started = time.monotonic()
                reply = await _transact(payload, read, timeout, **kw)
                if read is not None:
                    self.answered[_name].append((started, time.monotonic()))
                return reply

            line._send = logged_send
            line.transact = timed_transact

    def close(self) -> None:
        for line in self._lines.values():
            del line._send, line.transact  # the class's own again

    def motion_since(self, t: float) -> dict[str, list[bytes]]:
        out = {}
        for name, sent in self.sent.items():
            moves = [p for at, p in sent if at >= t and is_motion(name, p)]
            if moves:
                out[name] = moves
        return out

    def answered_since(self, device: str, t: float) -> bool:
        """Whether an exchange begun after ``t`` got its reply."""
        return any(started > t for started, _ in self.answered[device])


def hang_up(emulator: Any) -> None:
    """Hang the emulator's pty up now, whatever it is doing, until its fault switch is
    cleared: the ``disconnect`` fault, but at this instant (the switch alone acts when the next
    command arrives, and a unit in the middle of a move may be sent none)."""
    emulator.faults.set("disconnect")
    asyncio.get_running_loop().create_task(emulator._drop(until_cleared=True))


def set_speed(rig: Any, time_scale: float) -> None:
    """Change the simulated rig's pace now. Every axis is re-based where it is first (a move
    under way stops there), as a move's progress is reckoned in device time since its start."""
    axes = [*rig.stand.axes, *rig.arm._joints, rig.arm._jaw]
    for ptu in (rig.ptu_left, rig.ptu_right):
        axes += [ptu.pan, ptu.tilt]
    for axis in axes:
        axis.set_position(axis.position())
    rig.clock.time_scale = time_scale


_PTU_MOTION = re.compile(rb"^\s*(?:PP|TP|PO|TO)[-+]?\d", re.IGNORECASE)
_ISEL_MOTION = re.compile(rb"^@0[AMR]")
_ARM_MOTION = re.compile(rb"^(?:MP|DW|MJ|NT|GO|GC|GW)", re.IGNORECASE)


def is_motion(device: str, payload: bytes) -> bool:
    """Whether ``payload`` (as written to ``device``) commands motion."""
    if device.startswith("ptu"):
        return bool(_PTU_MOTION.match(payload))
    if device == "stand":
        return bool(_ISEL_MOTION.match(payload))
    return bool(_ARM_MOTION.match(payload))


def movers_state(sup: Supervisor) -> dict[str, str]:
    return {n: sup.devices[n].state.value for n in MOVERS}


def any_moving(sup: Supervisor) -> list[str]:
    return [n for n in MOVERS if sup.devices[n].state == DeviceState.MOVING]


def emulators_moving(rig: Any) -> list[str]:
    """Simulator truth: which units are physically in motion."""
    out = []
    if rig.arm.moving:
        out.append("arm")
    for name, ptu in (("ptu_left", rig.ptu_left), ("ptu_right", rig.ptu_right)):
        if ptu.pan.moving() or ptu.tilt.moving():
            out.append(name)
    if any(a.moving() for a in rig.stand.axes):
        out.append("stand")
    return out


# -- figures -------------------------------------------------------------------------------------


def percentile(values: Iterable[float], q: float) -> float:
    """The ``q`` (0-100) percentile, nearest rank."""
    data = sorted(values)
    if not data:
        return math.nan
    k = max(0, min(len(data) - 1, math.ceil(q / 100 * len(data)) - 1))
    return data[k]


def record(section: str, row: dict[str, Any]) -> None:
    """Append ``row`` to ``section`` of the report file (when ``GRASPD_RELIABILITY_JSON`` is
    set). Safe against concurrent writers (an exclusive lock on the file)."""
    path = os.environ.get(REPORT_ENV)
    if not path:
        return
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with open(p, "a+", encoding="utf-8") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        f.seek(0)
        text = f.read()
        data: dict[str, Any] = json.loads(text) if text.strip() else {}
        data.setdefault(section, []).append(row)
        f.seek(0)
        f.truncate()
        json.dump(data, f, indent=1, sort_keys=True, default=str)


# -- the report's tables ---------------------------------------------------------------------------


def _cell(v: Any) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "**no**"
    if isinstance(v, float):
        return f"{v:.3g}"
    text = re.sub(r"/tmp/graspd-rig-\w+/", "", str(v))  # a pty's path differs every run
    text = text.replace(" (device disconnected or multiple access on port?)", "")
    return text.replace("|", "\\|").replace("\n", " ")


def table(rows: list[dict[str, Any]], columns: list[tuple[str, str]]) -> str:
    head = "| " + " | ".join(title for _, title in columns) + " |"
    rule = "| " + " | ".join("---" for _ in columns) + " |"
    body = ["| " + " | ".join(_cell(r.get(k)) for k, _ in columns) + " |" for r in rows]
    return "\n".join([head, rule, *body])


FAULT_COLUMNS = [
    ("device", "device"),
    ("mode", "fault"),
    ("outcome", "grasp outcome"),
    ("reason", "reason given"),
    ("detect_s", "fault → outcome (s)"),
    ("halted", "all stopped, nothing sent"),
    ("stopped_after_s", "last motion after outcome (s)"),
    ("api_fault", "API: faulted + last_fault"),
    ("latched", "latched after clear"),
    ("recovery", "grasp after reset"),
]


def main(argv: list[str]) -> int:
    data = json.loads(Path(argv[1]).read_text())
    for section, rows in sorted(data.items()):
        print(f"## {section}\n")
        if section == "fault_matrix":
            rows = sorted(rows, key=lambda r: (r["device"], r["mode"]))
            print(table(rows, FAULT_COLUMNS))
        else:
            keys: list[str] = []
            for r in rows:
                keys += [k for k in r if k not in keys]
            print(table(rows, [(k, k) for k in keys]))
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
