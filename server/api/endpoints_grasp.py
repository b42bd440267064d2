"""Grasps on demand and the vergence switch."""

from __future__ import annotations

from typing import Any

from server.api.context import Context
from server.api.endpoints_place import TARGET, place_target
from server.api.errors import ApiError, invalid, not_found
from server.api.registry import Endpoint, Param
from server.control.loops import ALL_METHODS, GraspRecord
from server.daemon.jog import OperatorBusy
from server.pipeline.estimator import Estimator
from server.sim.oracle import OracleEstimator

GRASP_METHODS = (*ALL_METHODS, "oracle")
"""Every estimate the README's tables compare; the oracle reads the simulator's truth."""

GRASP_ID = Param("id", "string", "The grasp's id, as POST grasp returned it.", in_path=True)


def summary(record: GraspRecord) -> dict[str, Any]:
    data = record.as_dict()
    data["repetitions"] = len(record.repetitions)
    return data


async def start_grasp(ctx: Context, params: dict[str, Any]) -> Any:
    if ctx.api.operator.homing:
        raise OperatorBusy("homing is under way")
    method = params.get("method") or ctx.api.control.config.grasp_method
    estimator: Estimator | None = None
    if method == "oracle":
        rig = ctx.api.supervisor.rig
        if rig is None:
            raise ApiError(
                409, "not_simulated", "the oracle reads the simulator's truth: simulated rig only"
            )
        estimator = OracleEstimator(rig)
    then = None
    if params.get("then") == "place":
        then = place_target(ctx, params, holding=False)
    elif any(k in params for k in ("x_mm", "y_mm", "z_mm")):
        raise invalid("invalid_value", "x_mm, y_mm and z_mm go with then: place")
    record = ctx.api.control.start_grasp(method, estimator=estimator, then_place=then)
    return {"id": record.id, "state": record.state, "method": method, "then": params.get("then")}


async def get_grasp(ctx: Context, params: dict[str, Any]) -> Any:
    record = ctx.api.control.grasp(params["id"])
    if record is None:
        raise not_found("no_such_grasp", f"no grasp {params['id']!r} (the last 50 are kept)")
    return {**record.as_dict(), "place": ctx.api.control.then(record.id)}


async def list_grasps(ctx: Context, params: dict[str, Any]) -> Any:
    return {"grasps": [summary(r) for r in ctx.api.control.grasps()]}


async def cancel_grasp(ctx: Context, params: dict[str, Any]) -> Any:
    return {"cancelled": await ctx.api.control.cancel()}


async def set_vergence(ctx: Context, params: dict[str, Any]) -> Any:
    ctx.api.control.set_vergence(params["on"])
    return {"vergence": params["on"]}


ENDPOINTS = [
    Endpoint(
        "grasp.start", start_grasp, "POST", "grasp",
        params=(Param("method", "string", "How the reach is estimated (default: the "
                      "config's [control] grasp_method; oracle: simulated rig only).",
                      choices=GRASP_METHODS),
                Param("then", "string", "place: once held, set it down at x_mm, y_mm, z_mm "
                      "(as POST place; none of them: a free spot).", choices=("place",)),
                *TARGET),
        mutates=True, status=202, errors=(409, 503),
        summary="Start a grasp; poll GET grasp/{id} (or subscribe to 'grasp') for its end.",
    ),
    Endpoint(
        "grasp.get", get_grasp, "GET", "grasp/{id}", params=(GRASP_ID,), errors=(404,),
        summary="One grasp: state, outcome, and every repetition's estimate and command.",
    ),
    Endpoint(
        "grasp.list", list_grasps, "GET", "grasps",
        summary="The last 50 grasps, oldest first (repetitions counted, not listed).",
    ),
    Endpoint(
        "grasp.cancel", cancel_grasp, "POST", "grasp/cancel", mutates=True,
        summary="Cancel the running grasp (cancelled: false if none ran).",
    ),
    Endpoint(
        "vergence.set", set_vergence, "POST", "vergence",
        params=(Param("on", "boolean", "Keep both cameras fixating the object.",
                      required=True),),
        mutates=True, errors=(503,),
        summary="Switch the vergence loop on or off.",
    ),
]  # fmt: skip
