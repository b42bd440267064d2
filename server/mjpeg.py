"""MJPEG over HTTP, shared by the daemon's camera streams and ``graspd sim``'s cameras.

A stream is ``multipart/x-mixed-replace`` with a ``Content-Length`` per part, the form
FFmpeg's ``mpjpeg`` demuxer reads (so ``cv2.VideoCapture(url, cv2.CAP_FFMPEG)`` opens it). A
``PartSource`` encodes each frame once for all its viewers; a viewer that is slow to take
parts misses the ones in between and never holds up the source or the other viewers.
"""

from __future__ import annotations

import asyncio
import contextlib
from typing import Generic, Protocol, TypeVar

import cv2
import numpy as np
from aiohttp import web

BOUNDARY = "graspdframe"
CONTENT_TYPE = f"multipart/x-mixed-replace; boundary={BOUNDARY}"
HEADERS = {
    "Content-Type": CONTENT_TYPE,
    "Cache-Control": "no-cache, no-store, must-revalidate",
    "Pragma": "no-cache",
}


class Part(Protocol):
    @property
    def seq(self) -> int:
        """Counts the source's parts from 1."""

    @property
    def part(self) -> bytes:
        """The whole multipart part (boundary, headers, JPEG, CR LF)."""


class PartSource(Protocol):
    @property
    def seq(self) -> int:
        """The latest part's ``seq`` (0: none yet)."""

    def watching(self) -> contextlib.AbstractAsyncContextManager[None]:
        """Parts are produced while at least one such block is open."""

    async def next_part(self, after: int) -> Part | None:
        """The latest part once its ``seq`` exceeds ``after``; None when closing."""


P = TypeVar("P", bound=Part)


class LatestPart(Generic[P]):
    """A source's newest part, and the viewers waiting for a newer one (a source keeps one
    and serves ``seq`` and ``next_part`` from it)."""

    def __init__(self) -> None:
        self.latest: P | None = None
        self.closed = False
        self._cond = asyncio.Condition()

    @property
    def seq(self) -> int:
        return self.latest.seq if self.latest is not None else 0

    async def publish(self, part: P) -> None:
        self.latest = part
        async with self._cond:
            self._cond.notify_all()

    async def next_part(self, after: int) -> P | None:
        async with self._cond:
            await self._cond.wait_for(
                lambda: self.closed or (self.latest is not None and self.latest.seq > after)
            )
        return None if self.closed else self.latest

    async def close(self) -> None:
        """Wake every waiter with None."""
        self.closed = True
        async with self._cond:
            self._cond.notify_all()


def encode_jpeg(image: np.ndarray, quality: int) -> bytes:
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


def multipart_part(jpeg: bytes) -> bytes:
    head = f"--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {len(jpeg)}\r\n\r\n"
    return head.encode("ascii") + jpeg + b"\r\n"


async def stream(request: web.Request, source: PartSource) -> web.StreamResponse:
    """Write ``source``'s parts to the viewer for as long as it stays."""
    response = web.StreamResponse(headers=HEADERS)
    await response.prepare(request)
    async with source.watching():
        # Start from the next part: the latest may be stale, left from an earlier viewer.
        seq = source.seq
        while True:
            part = await source.next_part(seq)
            if part is None:
                break
            seq = part.seq
            try:
                await response.write(part.part)
            except (ConnectionError, RuntimeError):
                break  # the viewer went away
    return response
