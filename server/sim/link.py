"""Pseudo-terminal links: how an emulator looks like a serial device to a driver.

Each link owns a pty pair and a stable symlink to its slave side (like a udev
``/dev/serial/by-id`` name), so that a driver can reopen the same path after the emulator
dropped the connection and came back on a fresh pty.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import tty
from pathlib import Path


class PtyLink:
    """The emulator's end of a pseudo-terminal. ``path`` is what a driver opens."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._master: int | None = None
        self._slave: int | None = None
        self._chunks: asyncio.Queue[bytes] = asyncio.Queue()
        self._loop: asyncio.AbstractEventLoop | None = None

    @property
    def is_open(self) -> bool:
        return self._master is not None

    def open(self) -> None:
        """Create a fresh pty pair and point ``path`` at its slave."""
        self._loop = asyncio.get_running_loop()
        master, slave = os.openpty()
        # Raw mode with no echo: a serial line passes bytes through untouched. Keeping our
        # own slave fd open means reads on the master never fail while no driver is attached.
        tty.setraw(slave)
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        tmp = self.path.with_name(self.path.name + ".tmp")
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        tmp.symlink_to(os.ttyname(slave))
        os.replace(tmp, self.path)
        self._chunks = asyncio.Queue()
        self._loop.add_reader(master, self._on_readable)

    def _on_readable(self) -> None:
        assert self._master is not None
        try:
            data = os.read(self._master, 4096)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data = b""
        if data:
            self._chunks.put_nowait(data)

    async def read(self) -> bytes:
        """Next chunk of bytes from the driver; b"" once the link is closed."""
        if self._master is None:
            return b""
        return await self._chunks.get()

    def write(self, data: bytes) -> None:
        if self._master is None or not data:
            return
        view = memoryview(data)
        while view:
            try:
                n = os.write(self._master, view)
            except BlockingIOError:
                continue  # a pty buffer of 4 KiB+ never fills at our reply sizes
            except OSError:
                return
            view = view[n:]

    def close(self) -> None:
        """Hang up: the driver's next read or write fails, as when a cable is pulled."""
        if self._master is not None and self._loop is not None:
            self._loop.remove_reader(self._master)
        for fd in (self._master, self._slave):
            if fd is not None:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = None
        self._chunks.put_nowait(b"")
        # A pulled USB adapter takes its /dev/serial/by-id link with it; a stale link here
        # would point at a pts number the kernel may hand to another process's pty.
        self.path.unlink(missing_ok=True)

    def remove(self) -> None:
        self.close()
