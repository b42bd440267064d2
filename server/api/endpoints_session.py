"""The session's own methods: tickets for browsers, and (websocket only) subscriptions."""

from __future__ import annotations

from typing import Any

from server.api.context import Context
from server.api.errors import bad_request
from server.api.messages import TOPICS
from server.api.registry import Endpoint, Param, number


async def ticket(ctx: Context, params: dict[str, Any]) -> Any:
    auth = ctx.api.auth
    return {"ticket": auth.issue(), "expires_in_s": auth.ttl_s}


async def subscribe(ctx: Context, params: dict[str, Any]) -> Any:
    if ctx.client is None:
        raise bad_request("websocket_only", "subscribe is a websocket method")
    reply, snapshots = ctx.api.telemetry.subscribe(
        ctx.client, params["topics"], params.get("fields"), params.get("rate_hz")
    )
    ctx.after_reply.append(snapshots)
    return reply


async def unsubscribe(ctx: Context, params: dict[str, Any]) -> Any:
    if ctx.client is None:
        raise bad_request("websocket_only", "unsubscribe is a websocket method")
    return ctx.api.telemetry.unsubscribe(ctx.client, params.get("topics"))


TOPIC_LIST = Param("topics", "strings", "Some of: " + ", ".join(TOPICS) + ".", choices=TOPICS)

ENDPOINTS = [
    Endpoint(
        "auth.ticket", ticket, "POST", "auth/ticket", mutates=True,
        summary="A one-shot ticket for ?token= on the websocket and the camera streams "
        "(browsers cannot set headers there); valid once, for 30 s.",
    ),
    Endpoint(
        "subscribe", subscribe,
        params=(
            Param("topics", "strings", TOPIC_LIST.doc, required=True, choices=TOPICS),
            Param("fields", "strings", "Only these dotted paths of the state "
                  "(devices.arm.position, estop ...)."),
            number("rate_hz", "State updates a second at most (default and ceiling: the "
                   "daemon's telemetry rate).", 0.1, 100.0),
        ),
        summary="Websocket only: a snapshot of each topic, then its changes.",
    ),
    Endpoint(
        "unsubscribe", unsubscribe, params=(TOPIC_LIST,),
        summary="Websocket only: stop topics (all if none are given).",
    ),
]  # fmt: skip
