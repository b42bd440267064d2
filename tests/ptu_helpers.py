"""Test helpers for the PTU: a raw serial client on a pty and a running emulator."""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import AsyncIterator, Callable
from pathlib import Path

import serial_asyncio_fast

from server.sim.clock import SimClock
from server.sim.emulators.ptu import PtuEmulator


class RawPort:
    """The driver's end of a pty, spoken to byte by byte."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader = reader
        self.writer = writer

    @classmethod
    async def open(cls, path: str | Path) -> RawPort:
        reader, writer = await serial_asyncio_fast.open_serial_connection(
            url=str(path), baudrate=9600
        )
        return cls(reader, writer)

    def send(self, data: bytes) -> None:
        self.writer.write(data)

    async def line(self, timeout: float = 1.0) -> bytes:
        """The next reply line, CR LF included."""
        return await asyncio.wait_for(self.reader.readuntil(b"\r\n"), timeout)

    async def ask(self, data: bytes, timeout: float = 1.0) -> bytes:
        self.send(data)
        return await self.line(timeout)

    async def read_for(self, seconds: float) -> bytes:
        """Everything that arrives within ``seconds``."""
        out = bytearray()
        loop = asyncio.get_running_loop()
        end = loop.time() + seconds
        while (left := end - loop.time()) > 0:
            try:
                chunk = await asyncio.wait_for(self.reader.read(4096), left)
            except TimeoutError:
                break
            if not chunk:
                break
            out.extend(chunk)
        return bytes(out)

    async def close(self) -> None:
        self.writer.close()
        with contextlib.suppress(Exception):
            await asyncio.wait_for(self.writer.wait_closed(), 1.0)


@contextlib.asynccontextmanager
async def running_ptu(
    path: Path, time_scale: float = 0.0, **kwargs: float
) -> AsyncIterator[PtuEmulator]:
    emu = PtuEmulator(SimClock(time_scale), **kwargs)
    await emu.start(path)
    try:
        yield emu
    finally:
        await emu.close()


async def wait_until(predicate: Callable[[], bool], timeout: float = 3.0) -> None:
    """Poll ``predicate`` until it holds; fail the test after ``timeout`` seconds."""
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while not predicate():
        if loop.time() > end:
            raise AssertionError(f"condition not met within {timeout} s")
        await asyncio.sleep(0.01)
