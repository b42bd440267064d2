"""Structured logs: one ``key=value`` line per event, to stderr.

Device code logs with key=value templates (``"device=%s state=%s"``); the formatter quotes
the values that need it, so a fault message with spaces stays one parsable field. Any
other message becomes ``msg="..."``.
"""

from __future__ import annotations

import logging
import re
import sys
import time
from typing import Any, TextIO

LEVELS = ("debug", "info", "warning", "error")

# key=%s fields, and key=literal ones beside them ("event=emergency_stop reason=%s").
_KV_TEMPLATE = re.compile(r"(\w+=(%[-#0-9.]*[sdifr]|[^\s%]+)\s*)+")
# Control characters (C0 but tab, DEL, C1) and Unicode line breaks: in a value they would
# forge a line of their own, or rewrite the terminal's.
_CONTROL = re.compile("[\x00-\x08\x0a-\x1f\x7f-\x9f\u2028\u2029]")
_NAMED = {"\n": "\\n", "\r": "\\r"}


def _escaped(m: re.Match[str]) -> str:
    c = m.group()
    return _NAMED.get(c) or (f"\\x{ord(c):02x}" if ord(c) < 0x100 else f"\\u{ord(c):04x}")


def escape_control(text: str) -> str:
    """``text`` on one line: CR, LF and the other control characters as escapes."""
    return _CONTROL.sub(_escaped, text)


_KV_MESSAGE = re.compile(r"\w+=\S")
_BARE = re.compile(r"[^\s\"'=]+")


def quote(value: Any) -> str:
    """A value as it goes after ``key=``: bare when it can be, else double-quoted."""
    text = str(value)
    if text and _BARE.fullmatch(text):
        return text
    escaped = escape_control(text.replace("\\", "\\\\").replace('"', '\\"'))
    return f'"{escaped}"'


def kv(**fields: Any) -> str:
    """``kv(device="arm", state="ready")`` -> ``device=arm state=ready``."""
    return " ".join(f"{k}={quote(v)}" for k, v in fields.items())


class KeyValueFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        ts = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created))
        head = f"ts={ts}.{int(record.msecs):03d}Z level={record.levelname.lower()}"
        head += f" logger={record.name}"
        # Escaped once more as a whole: a message that is not a key=value template may hold
        # client text too, and only the traceback below may span lines.
        line = f"{head} {escape_control(self._message(record))}"
        if record.exc_info:
            # A traceback stays readable on the lines that follow, indented.
            trace = self.formatException(record.exc_info)
            line += "\n" + "\n".join("    " + t for t in trace.splitlines())
        return line

    @staticmethod
    def _message(record: logging.LogRecord) -> str:
        template = record.msg if isinstance(record.msg, str) else None
        args = record.args
        if template is not None and isinstance(args, tuple) and _KV_TEMPLATE.fullmatch(template):
            try:
                return template % tuple(quote(a) if isinstance(a, str) else a for a in args)
            except (TypeError, ValueError):
                pass
        message = record.getMessage()
        if _KV_MESSAGE.match(message):
            return message
        return f"msg={quote(message)}"


def configure(level: str = "info", stream: TextIO | None = None) -> None:
    """Send every log record to stderr as key=value lines, at ``level`` and above."""
    if level not in LEVELS:
        raise ValueError(f"log level must be one of {', '.join(LEVELS)}")
    handler = logging.StreamHandler(stream or sys.stderr)
    handler.setFormatter(KeyValueFormatter())
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    root.addHandler(handler)
    root.setLevel(level.upper())
    # One line per HTTP request drowns the device events; shown only when debugging.
    logging.getLogger("aiohttp.access").setLevel("DEBUG" if level == "debug" else "WARNING")
