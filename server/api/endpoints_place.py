"""Putting the held object down, releasing it, and the demo (grasp, put down, again)."""

from __future__ import annotations

from typing import Any

from server.api.context import Context
from server.api.errors import ApiError, invalid, not_found
from server.api.registry import Endpoint, Param, number
from server.control.place import Grip
from server.daemon.control import NothingHeld, PlaceTarget
from server.daemon.demo import free_spot_near, start_demo
from server.daemon.jog import OperatorBusy

PLACE_ID = Param("id", "string", "The place's id, as POST place or release returned it.",
                 in_path=True)  # fmt: skip
TARGET = (
    number(
        "x_mm",
        "Where the object's base goes, robot frame (mm); x, y and z together, "
        "or none of them: a free spot near where the object was taken from.",
    ),
    number("y_mm", "See x_mm."),
    number("z_mm", "The surface's height: 0 is the table.", lo=0.0),
)


def place_target(ctx: Context, params: dict[str, Any], *, holding: bool = True) -> PlaceTarget:
    """The target given, or a free spot near where the object was taken (chosen now, or,
    ``holding`` False, once the grasp holds it); 422 for a partial one, 409 with nothing
    held."""
    given = [k for k in ("x_mm", "y_mm", "z_mm") if k in params]
    if given and len(given) < 3:
        raise invalid("missing_field", "give x_mm, y_mm and z_mm together, or none of them")
    if given:
        return (params["x_mm"], params["y_mm"], params["z_mm"])
    control = ctx.api.control

    def free(grip: Grip) -> tuple[float, float, float] | None:
        return free_spot_near(control, grip.o_mm)

    if not holding:
        return free
    grip = control.grip
    if grip is None:
        raise NothingHeld("nothing is held: grasp an object first")
    spot = free(grip)
    if spot is None:
        raise ApiError(409, "no_free_spot", "no free spot in reach near where it was taken")
    return spot


def held(ctx: Context) -> dict[str, Any] | None:
    grip = ctx.api.control.grip
    return None if grip is None else grip.as_dict()


async def start_place(ctx: Context, params: dict[str, Any]) -> Any:
    if ctx.api.operator.homing:
        raise OperatorBusy("homing is under way")
    spot = place_target(ctx, params)
    assert isinstance(spot, tuple)
    record = ctx.api.control.start_place(spot)
    return {"id": record.id, "kind": record.kind, "state": record.state}


async def start_release(ctx: Context, params: dict[str, Any]) -> Any:
    if ctx.api.operator.homing:
        raise OperatorBusy("homing is under way")
    record = ctx.api.control.start_place(None)
    return {"id": record.id, "kind": record.kind, "state": record.state}


async def get_place(ctx: Context, params: dict[str, Any]) -> Any:
    record = ctx.api.control.place(params["id"])
    if record is None:
        raise not_found("no_such_place", f"no place {params['id']!r} (the last 50 are kept)")
    return record.as_dict()


async def get_held(ctx: Context, params: dict[str, Any]) -> Any:
    return {"held": held(ctx)}


async def demo_start(ctx: Context, params: dict[str, Any]) -> Any:
    if ctx.api.operator.homing:
        raise OperatorBusy("homing is under way")
    record = start_demo(ctx.api.control, params["cycles"], params.get("seed"))
    return {"id": record.id, "state": record.state, "cycles": record.cycles}


async def demo_get(ctx: Context, params: dict[str, Any]) -> Any:
    record = ctx.api.control.demo
    if record is None:
        raise not_found("no_demo", "no demo has run in this session")
    return record.as_dict()


async def demo_cancel(ctx: Context, params: dict[str, Any]) -> Any:
    task = ctx.api.control.demo_task
    running = task is not None and not task.done()
    if running:
        await ctx.api.control.cancel()
    return {"cancelled": running}


ENDPOINTS = [
    Endpoint(
        "place.start", start_place, "POST", "place", params=TARGET, mutates=True, status=202,
        errors=(409, 503),
        summary="Set the held object down with its base at (x, y, z): over, down, open, up "
        "(409 nothing_held; 422 out of reach, nothing moved); poll GET place/{id}.",
    ),
    Endpoint(
        "place.release", start_release, "POST", "release", mutates=True, status=202,
        errors=(409, 503),
        summary="Open the jaws where the arm is, then go up; poll GET place/{id}.",
    ),
    Endpoint(
        "place.get", get_place, "GET", "place/{id}", params=(PLACE_ID,), errors=(404,),
        summary="One place or release: phase, outcome, and how far the object was dropped.",
    ),
    Endpoint(
        "place.held", get_held, "GET", "held",
        summary="What the controller holds (from the grasp that took it), or null.",
    ),
    Endpoint(
        "demo.start", demo_start, "POST", "demo",
        params=(Param("cycles", "integer", "How many grasp and put-down cycles.", minimum=1,
                      maximum=1000, default=5),
                Param("seed", "integer", "Seed of the spots' draw (default: fresh).",
                      minimum=0, maximum=2**32 - 1)),
        mutates=True, status=202, errors=(409, 503),
        summary="Grasp the object, set it down at a random free spot in view, again; "
        "GET demo for its cycles, POST demo/cancel (or grasp/cancel, stop) to end it.",
    ),
    Endpoint(
        "demo.get", demo_get, "GET", "demo", errors=(404,),
        summary="The last demo: every cycle's grasp and put-down, and how many succeeded.",
    ),
    Endpoint(
        "demo.cancel", demo_cancel, "POST", "demo/cancel", mutates=True,
        summary="Cancel the demo and the grasp or place it is running.",
    ),
]  # fmt: skip
