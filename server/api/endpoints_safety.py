"""Emergency stop, reset and homing."""

from __future__ import annotations

from typing import Any

from server.api.context import Context
from server.api.registry import MAX_TEXT, Endpoint, Param


def short_reason(text: str) -> str:
    """The stop's reason as kept (state, log): cut to ``MAX_TEXT`` characters. A long reason
    is cut rather than refused: an emergency stop is never refused for its wording."""
    return text if len(text) <= MAX_TEXT else text[: MAX_TEXT - 1] + "…"


async def stop(ctx: Context, params: dict[str, Any]) -> Any:
    reason = short_reason(params.get("reason") or f"emergency stop ({ctx.transport})")
    cancelled = await ctx.api.operator.stop(reason)
    return {"estop": ctx.api.supervisor.snapshot()["estop"], "grasp_cancelled": cancelled}


async def reset(ctx: Context, params: dict[str, Any]) -> Any:
    await ctx.api.operator.reset()
    return {"estop": ctx.api.supervisor.snapshot()["estop"]}


async def home(ctx: Context, params: dict[str, Any]) -> Any:
    done = await ctx.api.operator.home()
    return {"done": done}


ENDPOINTS = [
    Endpoint(
        "rig.stop", stop, "POST", "stop",
        params=(Param("reason", "string", f"Why, for the log and the state (cut to {MAX_TEXT} "
                      "characters).", max_length=None),),
        mutates=True,
        summary="Emergency stop: every device halted at once, the grasp cancelled, vergence "
        "held; latched until POST reset.",
    ),
    Endpoint(
        "rig.reset", reset, "POST", "reset", mutates=True,
        summary="Clear the e-stop latch and every device's fault (devices re-home if they "
        "must); vergence resumes.",
    ),
    Endpoint(
        "rig.home", home, "POST", "home", mutates=True, status=202, errors=(409, 503),
        summary="Home every moving device again; done: false while it goes on (see state).",
    ),
]  # fmt: skip
