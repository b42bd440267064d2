"""Jogging each device by hand: the pan-tilt units, the stand's axes, the arm and its jaws.

Each answers the driver's CommandResult: ``requested``, ``sent`` (after clipping) and the
``clipped`` fields. The bounds here only catch unit mistakes (metres for millimetres); the
devices' own limits refuse a move before anything is sent (422 ``out_of_range``: the arm's
workspace) or clip it (the pan-tilt units, the stand, the jaws).
"""

from __future__ import annotations

from typing import Any

from server.api.context import Context
from server.api.registry import Endpoint, Param, number

DEG = 360.0
MM = 2000.0
JAW_MM = 200.0
SIDE = Param("side", "string", "Which camera's unit.", choices=("left", "right"), in_path=True)
STAND_AXES = ("left_mm", "right_mm", "height_mm")
JOG_ERRORS = (409, 503)


async def ptu_move_to(ctx: Context, params: dict[str, Any]) -> Any:
    return await ctx.api.operator.ptu_move(
        params["side"], params.get("pan_deg"), params.get("tilt_deg"), relative=False
    )


async def ptu_move_by(ctx: Context, params: dict[str, Any]) -> Any:
    return await ctx.api.operator.ptu_move(
        params["side"], params.get("pan_deg"), params.get("tilt_deg"), relative=True
    )


async def stand_move_to(ctx: Context, params: dict[str, Any]) -> Any:
    axes = {k: params[k] for k in STAND_AXES if k in params}
    return await ctx.api.operator.stand_move(axes, relative=False)


async def stand_move_by(ctx: Context, params: dict[str, Any]) -> Any:
    axes = {k: params[k] for k in STAND_AXES if k in params}
    return await ctx.api.operator.stand_move(axes, relative=True)


async def arm_move_to(ctx: Context, params: dict[str, Any]) -> Any:
    return await ctx.api.operator.arm_move_to(
        params["x_mm"], params["y_mm"], params["z_mm"],
        params.get("pitch_deg"), params.get("roll_deg"),
    )  # fmt: skip


async def arm_move_by(ctx: Context, params: dict[str, Any]) -> Any:
    d = [params.get(k, 0.0) for k in ("dx_mm", "dy_mm", "dz_mm")]
    return await ctx.api.operator.arm_move_by(*d)


async def jaw_set(ctx: Context, params: dict[str, Any]) -> Any:
    return await ctx.api.operator.jaw("set", params["mm"])


async def jaw_open(ctx: Context, params: dict[str, Any]) -> Any:
    return await ctx.api.operator.jaw("open")


async def jaw_close(ctx: Context, params: dict[str, Any]) -> Any:
    return await ctx.api.operator.jaw("close")


def _ptu(relative: bool) -> tuple[Param, ...]:
    what = "Offset" if relative else "Target"
    return (
        SIDE,
        number("pan_deg", f"{what} pan (degrees); clipped to the unit's limits.", -DEG, DEG),
        number("tilt_deg", f"{what} tilt (degrees); clipped to the unit's limits.", -DEG, DEG),
    )


def _stand(relative: bool) -> tuple[Param, ...]:
    what = "Offset of" if relative else "Target of"
    return tuple(
        number(axis, f"{what} the {axis.removesuffix('_mm')} axis (mm); clipped to its travel.",
               -MM, MM)
        for axis in STAND_AXES
    )  # fmt: skip


ENDPOINTS = [
    Endpoint(
        "ptu.move_to", ptu_move_to, "POST", "ptu/{side}/move_to", params=_ptu(False),
        any_of=("pan_deg", "tilt_deg"), mutates=True, errors=JOG_ERRORS,
        summary="Move a pan-tilt unit to absolute angles (an axis left out stays).",
    ),
    Endpoint(
        "ptu.move_by", ptu_move_by, "POST", "ptu/{side}/move_by", params=_ptu(True),
        any_of=("pan_deg", "tilt_deg"), mutates=True, errors=JOG_ERRORS,
        summary="Move a pan-tilt unit by offsets; requested and sent are the absolute targets.",
    ),
    Endpoint(
        "stand.move_to", stand_move_to, "POST", "stand/move_to", params=_stand(False),
        any_of=STAND_AXES, mutates=True, errors=JOG_ERRORS,
        summary="Move stand axes to absolute positions (an axis left out stays).",
    ),
    Endpoint(
        "stand.move_by", stand_move_by, "POST", "stand/move_by", params=_stand(True),
        any_of=STAND_AXES, mutates=True, errors=JOG_ERRORS,
        summary="Move stand axes by offsets.",
    ),
    Endpoint(
        "arm.move_to", arm_move_to, "POST", "arm/move_to",
        params=(
            number("x_mm", "Target of the gripper point P, robot frame (mm).", -MM, MM,
                   required=True),
            number("y_mm", "", -MM, MM, required=True),
            number("z_mm", "", -MM, MM, required=True),
            number("pitch_deg", "Gripper pitch (default: the present one).", -DEG, DEG),
            number("roll_deg", "Gripper roll (default: the present one).", -DEG, DEG),
        ),
        mutates=True, errors=JOG_ERRORS,
        summary="Move the gripper to a Cartesian pose; outside the workspace: 422, unsent.",
    ),
    Endpoint(
        "arm.move_by", arm_move_by, "POST", "arm/move_by",
        params=tuple(number(k, f"Offset along {k[1]} (mm; default 0).", -MM, MM)
                     for k in ("dx_mm", "dy_mm", "dz_mm")),
        any_of=("dx_mm", "dy_mm", "dz_mm"), mutates=True, errors=JOG_ERRORS,
        summary="Move the gripper by a Cartesian offset; outside the workspace: 422, unsent.",
    ),
    Endpoint(
        "jaw.set", jaw_set, "POST", "arm/jaw",
        params=(number("mm", "Jaw opening (mm), clipped to the gripper's range.",
                       -JAW_MM, JAW_MM, required=True),),
        mutates=True, errors=JOG_ERRORS, summary="Set the jaw opening.",
    ),
    Endpoint("jaw.open", jaw_open, "POST", "arm/jaw/open", mutates=True, errors=JOG_ERRORS,
             summary="Open the jaws fully."),
    Endpoint("jaw.close", jaw_close, "POST", "arm/jaw/close", mutates=True, errors=JOG_ERRORS,
             summary="Close the jaws (they stop on whatever is between them)."),
]  # fmt: skip
