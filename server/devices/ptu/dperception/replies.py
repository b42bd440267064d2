"""Reading a PTU reply line and making sense of it, whatever echo and feedback mode the unit
is in.

A reply is ``[echo]*``, ``[echo]* <result>`` or ``[echo]! <message>``, ended by CR LF. The
echo, when the unit has it on, is the command exactly as sent; it lets a reply be matched to
its command, so lines echoing another command (the answer to a halt sent ahead of the queue,
or a late answer after a timeout) are recognised and skipped. A bare ``*`` where a query's
result is due is skipped likewise (a halt's answer with echo off). Terse (``* 1000``) and
verbose (``* Current Pan position is 1000``) results both carry their value as the first
number in the text.
"""

from __future__ import annotations

import asyncio
import logging
import re
from dataclasses import dataclass

from server.devices.errors import DeviceDisconnected, ProtocolError
from server.devices.serial_line import Reader

log = logging.getLogger("graspd.devices.ptu")

MAX_LINE = 256
MAX_STRAY_LINES = 8
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?")
_RESET_DONE = re.compile(r"(?:![PT])+\*")  # R's answer: each limit switch found, then *
_OTHER_ECHO = re.compile(r"[A-Za-z]{1,4}[-+]?\d*[ \r](?=[*!])")


@dataclass(frozen=True)
class Reply:
    ok: bool
    """False for a ``!`` error reply."""
    text: str
    """What follows the ``*`` or ``!``, stripped: a result, an error message, or empty."""

    def number(self) -> float:
        """The value of a query result, terse or verbose."""
        m = _NUMBER.search(self.text)
        if m is None:
            raise ProtocolError(f"no number in reply {self.text!r}")
        return float(m.group())


async def read_line(reader: asyncio.StreamReader) -> str:
    """One line up to CR LF. A byte no reply contains raises at once, so that line noise is
    told apart from silence without waiting for the timeout."""
    buf = bytearray()
    while not buf.endswith(b"\r\n"):
        b = await reader.read(1)
        if not b:
            raise DeviceDisconnected("connection closed in the middle of a reply")
        if not (0x20 <= b[0] < 0x7F or b in (b"\r", b"\n")):
            raise ProtocolError(f"garbled reply {bytes(buf + b)!r}")
        buf += b
        if len(buf) > MAX_LINE:
            raise ProtocolError(f"reply line too long ({len(buf)} bytes)")
    return buf[:-2].decode("ascii")


def classify(sent: str, line: str, query: bool) -> Reply | None:
    """The reply ``line`` to the command ``sent`` (delimiter included); None for a stray line
    that belongs to another command."""
    if line.startswith(sent):
        body = line[len(sent) :]
    elif line[:1] in ("*", "!"):
        body = line
    elif _OTHER_ECHO.match(line):
        return None
    else:
        raise ProtocolError(f"unparsable reply {line!r} to {sent!r}")
    if body.startswith("*"):
        text = body[1:].strip()
        if query and not text:
            return None
        return Reply(True, text)
    if _RESET_DONE.fullmatch(body):
        return Reply(True, "")
    if body.startswith("!"):
        return Reply(False, body[1:].strip())
    raise ProtocolError(f"unparsable reply {line!r} to {sent!r}")


def reply_reader(sent: bytes, query: bool) -> Reader[Reply]:
    """A SerialLine reader for the reply to ``sent``."""
    sent_text = sent.decode("ascii")

    async def _read(reader: asyncio.StreamReader) -> Reply:
        for _ in range(MAX_STRAY_LINES):
            line = await read_line(reader)
            reply = classify(sent_text, line, query)
            if reply is not None:
                return reply
            log.debug("skipped stray line %r while waiting for the reply to %r", line, sent)
        raise ProtocolError(f"no reply to {sent!r} among {MAX_STRAY_LINES} stray lines")

    return _read
