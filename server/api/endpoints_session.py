"""The session's own methods: tickets for browsers, and (websocket only) subscriptions."""

from __future__ import annotations

from typing import Any

from server.api.auth import SCOPES
from server.api.context import Context
from server.api.errors import bad_request, forbidden
from server.api.messages import TOPICS
from server.api.registry import Endpoint, Param, number


async def ticket(ctx: Context, params: dict[str, Any]) -> Any:
    if ctx.client is not None and ctx.client.via_ticket:
        # A ticket is a narrow, short-lived grant; it must not breed lasting ones.
        raise forbidden("ticket_session", "a session opened by a ticket cannot mint tickets")
    auth = ctx.api.auth
    scope = params["scope"]
    return {"ticket": auth.issue(scope), "scope": scope, "expires_in_s": auth.ttl_s}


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
        "auth.ticket", ticket, "POST", "auth/ticket", mutates=True, errors=(403,),
        params=(Param("scope", "string", "The one route the ticket opens (under /api/v1/).",
                      default="ws", choices=SCOPES),),
        summary="A one-shot ticket for ?token= on the websocket or one camera route "
        "(browsers cannot set headers there); valid once, for 30 s, on that route only. "
        "Not over a websocket that was itself opened by a ticket (403).",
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
