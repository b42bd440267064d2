"""The operator's choice of object: a click in either camera's image."""

from __future__ import annotations

from typing import Any

from server.api.context import Context
from server.api.errors import ApiError
from server.api.registry import Endpoint, Param, number
from server.control.target import NoCandidate
from server.devices.camera.frame import CCIR_SIZE


async def choose_target(ctx: Context, params: dict[str, Any]) -> Any:
    try:
        return await ctx.api.control.choose_target(params["camera"], (params["u"], params["v"]))
    except NoCandidate as e:
        raise ApiError(404, "no_object_here", f"{params['camera']} image: {e}") from e


async def clear_target(ctx: Context, params: dict[str, Any]) -> Any:
    return ctx.api.control.clear_target()


async def get_target(ctx: Context, params: dict[str, Any]) -> Any:
    return {"target": ctx.api.control.target.as_dict()}


ENDPOINTS = [
    Endpoint(
        "target.choose", choose_target, "POST", "target",
        params=(
            Param("camera", "string", "The image clicked.", required=True,
                  choices=("left", "right")),
            number("u", "The click's column, image pixels.", 0.0, CCIR_SIZE[0] - 1,
                   required=True),
            number("v", "The click's row, image pixels.", 0.0, CCIR_SIZE[1] - 1,
                   required=True),
        ),
        mutates=True, errors=(404, 409, 503),
        summary="Choose the object to grasp by a click in one image; its match in the other "
        "comes from the verged heads. The vergence loop and the next grasp keep it "
        "(404 no_object_here: no candidate near the click).",
    ),
    Endpoint(
        "target.clear", clear_target, "DELETE", "target", mutates=True,
        summary="Forget the choice: the default rule (the smallest candidate) again.",
    ),
    Endpoint(
        "target.get", get_target, "GET", "target",
        summary="Where the chosen object is followed in each image (null: none chosen).",
    ),
]  # fmt: skip
