"""Secrets kept out of every read: values under secret-looking keys, and the credentials a
URL may carry (``rtsp://user:password@camera``) wherever a string holds one, in the config,
the state, the events and the telemetry alike."""

from __future__ import annotations

import re
from typing import Any

REDACTED = "<redacted>"
SECRET = re.compile(r"token|password|passwd|secret|key|credential", re.IGNORECASE)
# scheme://userinfo@ : the userinfo is everything before the last @ of the authority.
_URL_USERINFO = re.compile(r"([A-Za-z][A-Za-z0-9+.-]*://)[^/?#\s@]*@")


def redact_text(text: str) -> str:
    """``text`` with the user and password of every URL in it replaced."""
    if "@" not in text:  # the common case, at telemetry rates
        return text
    return _URL_USERINFO.sub(rf"\1{REDACTED}@", text)


def redact(value: Any) -> Any:
    """``value`` with every secret-looking key's value hidden (when it has one) and every
    string's URL credentials removed."""
    if isinstance(value, str):
        return redact_text(value)
    if isinstance(value, dict):
        return {
            k: (REDACTED if SECRET.search(str(k)) and v is not None else redact(v))
            for k, v in value.items()
        }
    if isinstance(value, (list, tuple)):
        return [redact(v) for v in value]
    return value
