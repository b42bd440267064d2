"""Emergency stop, reset and homing."""

from __future__ import annotations

from typing import Any

from server.api.context import Context
from server.api.registry import Endpoint, Param


async def stop(ctx: Context, params: dict[str, Any]) -> Any:
    reason = params.get("reason") or f"emergency stop ({ctx.transport})"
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
        params=(Param("reason", "string", "Why, for the log and the state."),),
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
