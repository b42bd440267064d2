"""The simulated rig's own controls: place the object, disturb the stand and the heads,
inject faults, read the truth. 404 ``not_simulated`` on real hardware.

Served twice from these same definitions and handlers: by the daemon over its embedded rig
(``/api/v1/sim/...``) and by ``graspd sim`` over its own (``server.simserve``).
"""

from __future__ import annotations

import math
from typing import Any

from server.api.context import Context
from server.api.errors import invalid
from server.api.registry import Endpoint, Param, number
from server.devices import names
from server.sim.emulators.isel import TRAVEL_MM
from server.sim.faults import CAMERA_MODES, SERIAL_MODES

# Bounds on disturbances: wide enough for any experiment on a table, narrow enough to catch
# a unit mix-up (metres for millimetres, radians for degrees is not caught, but 1e3 is).
OBJECT_XY_MM = 2000.0
OBJECT_Z_MM = (0.0, 1500.0)
STAND_XY_MM = 3000.0
STAND_YAW_DEG = 45.0
STAND_BASE_HEIGHT_MM = (0.0, 3000.0)
BUMP_DEG = 45.0
MAX_DELAY_S = 600.0

STAND_POSE = ("x_mm", "y_mm", "yaw_deg", "base_height_mm")
STAND_AXES = ("left_mm", "right_mm", "height_mm")
FAULT_DEVICES = names.SERIAL + names.CAMERAS


def fault_states(ctx: Context) -> dict[str, Any]:
    rig = ctx.api.rig()
    switches = {name: emu.faults for name, emu in rig.emulators.items()}
    switches |= {names.camera(side): sw for side, sw in rig.camera_faults.items()}
    out: dict[str, Any] = {}
    for name, sw in switches.items():
        f = sw.active
        out[name] = None if f is None else {"mode": f.mode, "count": f.count, "delay_s": f.delay_s}
    # The modes each device takes, so that a client (the dashboard) lists them from here.
    modes = {name: list(CAMERA_MODES if name in names.CAMERAS else SERIAL_MODES) for name in out}
    return {"faults": out, "modes": modes}


async def place_object(ctx: Context, params: dict[str, Any]) -> Any:
    rig = ctx.api.rig()
    rig.place_object(params["x"], params["y"], params["z"], params.get("shape", "cylinder"))
    return {"object": rig.truth().as_dict()["object"]}


async def add_object(ctx: Context, params: dict[str, Any]) -> Any:
    rig = ctx.api.rig()
    rig.add_object(params["x"], params["y"], params["z"], params.get("shape", "cylinder"))
    return {"objects": len(rig.truth().objects)}


async def move_stand(ctx: Context, params: dict[str, Any]) -> Any:
    rig = ctx.api.rig()
    # Every parameter was checked before this runs: nothing moves half-way.
    if any(k in params for k in STAND_POSE):
        rig.move_stand(**{k: params.get(k) for k in STAND_POSE})
    for axis, key in enumerate(STAND_AXES):
        if key in params:
            rig.displace_carriage(axis, params[key])
    return {"stand": rig.truth().as_dict()["stand"]}


async def bump_ptu(ctx: Context, params: dict[str, Any]) -> Any:
    rig = ctx.api.rig()
    side = params["side"]
    rig.bump_ptu(side, params.get("pan_deg", 0.0), params.get("tilt_deg", 0.0))
    pan, tilt = rig.truth().ptu[side]
    return {"ptu": {"side": side, "pan_deg": math.degrees(pan), "tilt_deg": math.degrees(tilt)}}


async def get_faults(ctx: Context, params: dict[str, Any]) -> Any:
    return fault_states(ctx)


async def set_fault(ctx: Context, params: dict[str, Any]) -> Any:
    device, mode = params["device"], params["mode"]
    modes = CAMERA_MODES if device in names.CAMERAS else SERIAL_MODES
    if mode not in modes:
        raise invalid("invalid_value", f"'mode' for {device} must be one of {', '.join(modes)}")
    ctx.api.rig().set_fault(device, mode, params.get("count"), params.get("delay_s", 1.0))
    return fault_states(ctx)


async def clear_faults(ctx: Context, params: dict[str, Any]) -> Any:
    ctx.api.rig().clear_faults()
    return fault_states(ctx)


async def truth(ctx: Context, params: dict[str, Any]) -> Any:
    return ctx.api.rig().truth().as_dict()


ENDPOINTS = [
    Endpoint(
        "sim.object", place_object, "POST", "sim/object",
        params=(
            number("x", "The object's base centre, robot frame (mm).",
                   -OBJECT_XY_MM, OBJECT_XY_MM, required=True),
            number("y", "", -OBJECT_XY_MM, OBJECT_XY_MM, required=True),
            number("z", "", *OBJECT_Z_MM, required=True),
            Param("shape", "string", "cylinder (default) or box.", choices=("cylinder", "box")),
        ),
        mutates=True, simulated=True, summary="Place the object.",
    ),
    Endpoint(
        "sim.add_object", add_object, "POST", "sim/objects",
        params=(
            number("x", "The new object's base centre, robot frame (mm).",
                   -OBJECT_XY_MM, OBJECT_XY_MM, required=True),
            number("y", "", -OBJECT_XY_MM, OBJECT_XY_MM, required=True),
            number("z", "", *OBJECT_Z_MM, required=True),
            Param("shape", "string", "cylinder (default) or box.", choices=("cylinder", "box")),
        ),
        mutates=True, simulated=True,
        summary="Add another object (the paper's, by default) beside those there: a "
        "candidate the operator may choose (truth: objects[1...]).",
    ),
    Endpoint(
        "sim.stand", move_stand, "POST", "sim/stand",
        params=(
            number("x_mm", "Where the whole stand stands on the table (mm).",
                   -STAND_XY_MM, STAND_XY_MM),
            number("y_mm", "", -STAND_XY_MM, STAND_XY_MM),
            number("yaw_deg", "", -STAND_YAW_DEG, STAND_YAW_DEG),
            number("base_height_mm", "", *STAND_BASE_HEIGHT_MM),
            *(number(k, "Push this carriage here by hand (mm from its reference): the "
                     "controller's step counter does not change." if i == 0 else "",
                     0.0, TRAVEL_MM[i]) for i, k in enumerate(STAND_AXES)),
        ),
        any_of=STAND_POSE + STAND_AXES, mutates=True, simulated=True,
        summary="Move the whole stand on the table, or push its carriages by hand: "
        "disturbances the controller is not told of.",
    ),
    Endpoint(
        "sim.bump", bump_ptu, "POST", "sim/ptu/{side}/bump",
        params=(
            Param("side", "string", "Which head.", choices=("left", "right"), in_path=True),
            number("pan_deg", "The knock's pan (degrees).", -BUMP_DEG, BUMP_DEG),
            number("tilt_deg", "The knock's tilt (degrees).", -BUMP_DEG, BUMP_DEG),
        ),
        any_of=("pan_deg", "tilt_deg"), mutates=True, simulated=True,
        summary="Knock a head: its true angles shift, the unit does not notice.",
    ),
    Endpoint("sim.faults", get_faults, "GET", "sim/faults", simulated=True,
             summary="The fault switches, by device."),
    Endpoint(
        "sim.set_fault", set_fault, "POST", "sim/faults",
        params=(
            Param("device", "string", "The device.", required=True, choices=FAULT_DEVICES),
            Param("mode", "string", "Serial: " + ", ".join(SERIAL_MODES) + "; cameras: "
                  + ", ".join(CAMERA_MODES) + ".", required=True,
                  choices=tuple(dict.fromkeys(SERIAL_MODES + CAMERA_MODES))),
            Param("count", "integer", "For the next this many commands or frames (default: "
                  "until cleared).", minimum=1),
            number("delay_s", "The delay of mode 'delay' (s).", 0.0, MAX_DELAY_S),
        ),
        mutates=True, simulated=True, summary="Set a device's fault switch.",
    ),
    Endpoint("sim.clear_faults", clear_faults, "DELETE", "sim/faults", mutates=True,
             simulated=True, summary="Clear every fault switch."),
    Endpoint("sim.truth", truth, "GET", "sim/truth", simulated=True,
             summary="True poses of the gripper, object, cameras and stand (for scoring)."),
]  # fmt: skip
