"""The serial line layer: one writer per port, request and reply with a timeout per command.

Built on pyserial-asyncio-fast (the maintained fork of pyserial-asyncio). Framing is the
caller's: ``transact`` takes a coroutine that reads one reply from the stream, such as
``read_line`` or ``read_exactly``. After a timeout or a garbled reply the input is flushed
before the next request, so that a late reply cannot be taken for the next one's; so is
it after a request whose caller was cancelled while it waited for the reply.

A motion command passes its device's gate (``gate``): called under the line's lock, just
before the bytes are written, it raises to drop the command (``server.devices.base``).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable, Callable
from dataclasses import dataclass
from typing import TypeVar

import serial
import serial_asyncio_fast

from server.devices.errors import DeviceDisconnected, DeviceTimeout, ProtocolError

T = TypeVar("T")
Reader = Callable[[asyncio.StreamReader], Awaitable[T]]


@dataclass(frozen=True)
class SerialConfig:
    port: str = ""
    """Device path (``/dev/ttyUSB0``) or pyserial URL; empty: not set (the embedded rig and a
    ports file fill it in, real hardware must set it)."""
    baudrate: int = 9600
    bytesize: int = 8
    """7 for a real Movemaster arm (7E2); 8 for everything else and for every emulator."""
    parity: str = "N"
    """``N``, ``E`` or ``O``. A Linux pty cannot hold parity: keep ``N`` on the emulators."""
    stopbits: float = 1
    timeout_s: float = 2.0
    """Default reply timeout per command."""


def read_line(terminator: bytes = b"\r\n", max_len: int = 512) -> Reader[bytes]:
    """A reply reader for line protocols; returns the line without its terminator."""

    async def _read(reader: asyncio.StreamReader) -> bytes:
        try:
            line = await reader.readuntil(terminator)
        except asyncio.IncompleteReadError as e:
            raise DeviceDisconnected("connection closed in the middle of a reply") from e
        except asyncio.LimitOverrunError as e:
            raise ProtocolError("reply line too long") from e
        if len(line) > max_len:
            raise ProtocolError(f"reply line too long ({len(line)} bytes)")
        return line[: -len(terminator)]

    return _read


def read_exactly(n: int) -> Reader[bytes]:
    async def _read(reader: asyncio.StreamReader) -> bytes:
        try:
            return await reader.readexactly(n)
        except asyncio.IncompleteReadError as e:
            raise DeviceDisconnected("connection closed in the middle of a reply") from e

    return _read


class SerialLine:
    def __init__(self, config: SerialConfig) -> None:
        self.config = config
        self._reader: asyncio.StreamReader | None = None
        self._writer: asyncio.StreamWriter | None = None
        self._lock = asyncio.Lock()
        self._dirty = False
        self.tx_log: list[bytes] = []  # the last commands sent, for tests and diagnostics

    @property
    def connected(self) -> bool:
        return self._writer is not None and not self._writer.is_closing()

    async def open(self) -> None:
        c = self.config
        try:
            self._reader, self._writer = await serial_asyncio_fast.open_serial_connection(
                url=c.port,
                baudrate=c.baudrate,
                bytesize=c.bytesize,
                parity=c.parity,
                stopbits=c.stopbits,
                exclusive=True,  # two drivers on one port would steal each other's replies
            )
        except (OSError, serial.SerialException, ValueError) as e:
            self._reader = self._writer = None
            raise DeviceDisconnected(f"cannot open {c.port}: {e}") from e
        self._dirty = True  # whatever sat in the device's buffer is not ours

    async def close(self) -> None:
        w, self._writer, self._reader = self._writer, None, None
        if w is not None:
            w.close()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(w.wait_closed(), 1.0)

    async def _flush_input(self) -> None:
        assert self._reader is not None
        while True:
            try:
                async with asyncio.timeout(0.02):
                    data = await self._reader.read(4096)
            except (TimeoutError, OSError, serial.SerialException):
                break
            if not data:
                break
        self._dirty = False

    def _send(self, payload: bytes) -> None:
        if not self.connected:
            raise DeviceDisconnected(f"{self.config.port} is not connected")
        assert self._writer is not None
        try:
            self._writer.write(payload)
        except (OSError, serial.SerialException) as e:
            raise DeviceDisconnected(f"write to {self.config.port} failed: {e}") from e
        self.tx_log.append(payload)
        del self.tx_log[:-200]

    async def transact(
        self,
        payload: bytes,
        read: Reader[T] | None,
        timeout: float | None = None,
        *,
        gate: Callable[[], None] | None = None,
    ) -> T | None:
        """Send ``payload`` and read one reply with ``read`` (None: a command with no reply).

        ``gate``: checked at the instant of writing; if it raises, nothing is written."""
        async with self._lock:
            if not self.connected:
                raise DeviceDisconnected(f"{self.config.port} is not connected")
            if self._dirty:
                await self._flush_input()
            if gate is not None:
                gate()  # no await between this check and the write
            self._send(payload)
            if read is None:
                return None
            assert self._reader is not None
            t = self.config.timeout_s if timeout is None else timeout
            try:
                # asyncio.timeout, not wait_for: on 3.11 wait_for can swallow a cancel that
                # lands as the read completes, and a cancelled grasp would carry on.
                async with asyncio.timeout(t):
                    return await read(self._reader)
            except TimeoutError as e:
                self._dirty = True
                raise DeviceTimeout(f"no reply to {payload!r} within {t:.1f} s") from e
            except ProtocolError:
                self._dirty = True
                raise
            except (OSError, serial.SerialException) as e:
                raise DeviceDisconnected(f"read from {self.config.port} failed: {e}") from e
            except BaseException:
                # Cancelled while waiting: the reply still comes, and must not be read as
                # the next request's (a cancelled grasp's ER taken for WH's answer).
                self._dirty = True
                raise

    def send_urgent(self, payload: bytes) -> None:
        """Write now, ahead of any request in flight (halts). Its reply is flushed later."""
        self._send(payload)
        self._dirty = True
