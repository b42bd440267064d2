"""Reading the daemon: its state, its configuration (secrets redacted) and its event log."""

from __future__ import annotations

import dataclasses
from typing import Any

from server.api.context import Context
from server.api.redact import REDACTED, redact
from server.api.registry import Endpoint, number

__all__ = ["ENDPOINTS", "REDACTED", "redact"]


async def get_state(ctx: Context, params: dict[str, Any]) -> Any:
    return ctx.api.state()  # redacted there, as the telemetry's


async def get_config(ctx: Context, params: dict[str, Any]) -> Any:
    return redact(dataclasses.asdict(ctx.api.supervisor.config))


async def get_events(ctx: Context, params: dict[str, Any]) -> Any:
    events = ctx.api.supervisor.events(params.get("since"))
    return {"events": [redact(dataclasses.asdict(e)) for e in events]}


ENDPOINTS = [
    Endpoint(
        "state.get", get_state, "GET", "state",
        summary="The whole state: devices, e-stop, tasks and the control loops.",
    ),
    Endpoint(
        "config.get", get_config, "GET", "config",
        summary="The configuration the daemon runs with; secrets such as the token redacted.",
    ),
    Endpoint(
        "events.list", get_events, "GET", "events",
        params=(number("since", "Only events after this Unix time."),),
        summary="The device event log (the last 500 state changes), oldest first.",
    ),
]  # fmt: skip
