"""What every serial emulator shares: framing, sequential execution and fault switches.

A concrete emulator splits the byte stream into commands and answers each one in
``handle``. The base applies the device's fault switch to every command:

- ``no_answer``: the command is swallowed (not executed, not answered);
- ``garbage``: the command is not executed and random bytes come back instead of a reply;
- ``delay``: the reply (and the execution) is held back ``delay_s`` wall seconds;
- ``error``: the device's own error reply (``error_reply``), command not executed;
- ``disconnect``: the pty is hung up. With a count the device comes back on a fresh pty at
  the same path at once; until cleared it stays away until the switch is cleared.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from abc import ABC, abstractmethod
from pathlib import Path

import numpy as np

from server.sim.backend import Backend
from server.sim.clock import SimClock
from server.sim.faults import FaultSwitch
from server.sim.kinematic import as_backend
from server.sim.link import PtyLink

log = logging.getLogger(__name__)


class SerialEmulator(ABC):
    name: str = "device"

    def __init__(
        self,
        world: Backend | SimClock,
        seed: int | np.random.SeedSequence = 0,
        unit: str | None = None,
    ) -> None:
        """``world``: the backend that owns the device's joints (a clock: a kinematic world
        of its own); ``unit``: the prefix of its joints' names there (default ``name``)."""
        self.world = as_backend(world)
        self.clock = self.world.clock
        self.unit = unit or self.name
        self.faults = FaultSwitch()
        self._rng = np.random.default_rng(seed)
        self._buf = bytearray()
        self._link: PtyLink | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._commands: asyncio.Queue[bytes] = asyncio.Queue()
        self.commands_seen = 0

    # -- what a protocol defines -------------------------------------------------------

    @abstractmethod
    def split(self, buf: bytearray) -> list[bytes]:
        """Remove and return every complete command (raw, delimiter included) in ``buf``."""

    @abstractmethod
    async def handle(self, raw: bytes) -> bytes | None:
        """Execute one command; return the reply bytes (None: the command has no reply)."""

    @abstractmethod
    def error_reply(self, raw: bytes) -> bytes | None:
        """The device's own error reply, for the ``error`` fault."""

    def immediate(self, raw: bytes) -> bool:
        """Commands executed on arrival even while an earlier one is still running (halts)."""
        return False

    def on_disconnect(self) -> None:  # noqa: B027 - optional hook
        """Called when the link drops (a device may lose volatile state)."""

    # -- running -------------------------------------------------------------------------

    async def start(self, path: str | Path) -> str:
        self._link = PtyLink(path)
        self._link.open()
        self._tasks = [
            asyncio.create_task(self._reader(), name=f"{self.name}-reader"),
            asyncio.create_task(self._executor(), name=f"{self.name}-executor"),
        ]
        return str(self._link.path)

    @property
    def path(self) -> str:
        assert self._link is not None
        return str(self._link.path)

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await t
        if self._link is not None:
            self._link.remove()

    async def _reader(self) -> None:
        assert self._link is not None
        while True:
            chunk = await self._link.read()
            if not chunk:
                await asyncio.sleep(0.01)
                continue
            self._buf.extend(chunk)
            for raw in self.split(self._buf):
                if self.immediate(raw):
                    await self._run_one(raw)
                else:
                    self._commands.put_nowait(raw)

    async def _executor(self) -> None:
        while True:
            raw = await self._commands.get()
            try:
                await self._run_one(raw)
            except Exception:  # an emulator bug must not kill the device
                log.exception("%s: error handling %r", self.name, raw)

    async def _run_one(self, raw: bytes) -> None:
        assert self._link is not None
        self.commands_seen += 1
        fault = self.faults.take()
        if fault is None:
            reply = await self.handle(raw)
        elif fault.mode == "no_answer":
            return
        elif fault.mode == "garbage":
            reply = bytes(self._rng.choice(list(b"#%&?~\x00\x7f\xff\x13Qz"), 7).tolist())
        elif fault.mode == "error":
            reply = self.error_reply(raw)
        elif fault.mode == "delay":
            await asyncio.sleep(fault.delay_s)
            reply = await self.handle(raw)
        elif fault.mode == "disconnect":
            await self._drop(until_cleared=fault.count is None)
            return
        else:  # pragma: no cover - FaultSwitch validates modes
            reply = None
        if reply:
            self._link.write(reply)

    async def _drop(self, until_cleared: bool) -> None:
        assert self._link is not None
        self._link.close()
        self._buf.clear()
        while not self._commands.empty():
            self._commands.get_nowait()
        self.on_disconnect()
        while until_cleared and self.faults.active is not None:
            await asyncio.sleep(0.05)
        self._link.open()
