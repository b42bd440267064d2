"""Putting the held object down over the API, checked against the simulator's truth.

Grasp, place, grasp again five times in a row with no ``/sim`` call; refusals that change
nothing (nothing held, out of reach, a grasp with the object held); release; ``then:
place``; the demo's cycles.

Where a placed object may rest: along the gripper's axis within ``ALONG_MM`` of the
target, the jaws' half-length (34 mm long in the MJCF: held by their faces, its centre lies
within them, wherever the grasp closed and the friction hold let it slide on the way);
across within ``ACROSS_MM`` (the coupled jaws centre it, but an object held off-centre
along them, by its upper half when taken off the table, swings round the axis through the
jaws and lands up to about half its 15 mm width aside). Measured: up to 16.1 mm along and
6.1 mm across (docs/place.md).
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import os
import subprocess
import sys
from pathlib import Path

import api_support
import numpy as np
import pytest
from api_support import Caller
from conftest import until
from rig_support import embedded_daemon, fast_config

from server.daemon.demo import DemoRecord, run_demo

pytestmark = pytest.mark.slow

api_fixture = api_support.api_fixture
make_client_fixture = api_support.make_client_fixture


@pytest.fixture(name="rig")
async def rig_fixture():
    """The embedded rig at time scale 0, every reply timeout 10 s and the watchdog's 60 s:
    this file checks where objects go, not how fast a loaded machine answers."""
    cfg = fast_config()
    cfg.control.watchdog_stall_s = 60.0
    for name, dev in cfg.devices.items():
        cfg.devices[name] = dataclasses.replace(dev, timeout_s=10.0)
    for side in ("left", "right"):
        cam = getattr(cfg.cameras, side)
        setattr(cfg.cameras, side, dataclasses.replace(cam, frame_timeout_s=10.0))
    async with embedded_daemon(cfg) as rig:
        yield rig


ACROSS_MM = 8.0
ALONG_MM = 17.0
UPRIGHT_COS = math.cos(math.radians(10.0))
SPOTS = [(255.0, 35.0), (345.0, -30.0), (260.0, -40.0), (340.0, 40.0), (300.0, 60.0)]
"""On the table round the post the object starts on (300, 0): 54-60 mm from it, and each
more than 40 mm from the one before."""


@pytest.fixture
async def call(api):
    caller = Caller(api, "rest")
    yield caller
    await caller.close()


async def finish(call: Caller, method: str, ident: str, timeout: float = 90.0) -> dict:
    got: dict = {}

    async def done() -> bool:
        nonlocal got
        status, got = await call(method, {"id": ident})
        assert status == 200, got
        return bool(got["state"] == "done")

    deadline = asyncio.get_running_loop().time() + timeout
    while not await done():
        assert asyncio.get_running_loop().time() < deadline, f"{method} {ident} not done"
        await asyncio.sleep(0.05)
    return got


def placed_error(base_mm, target) -> tuple[float, float]:
    """The resting base's offset from the target: along the gripper's (radial) axis, across."""
    d = np.asarray(base_mm[:2]) - np.asarray(target[:2])
    u = np.asarray(target[:2]) / np.hypot(*target[:2])
    along = float(d @ u)
    return along, float(abs(d[0] * -u[1] + d[1] * u[0]))


def arm_pose(sup) -> list[float]:
    pose = sup.devices["arm"].pose()
    return [pose[k] for k in ("x_mm", "y_mm", "z_mm")]


async def test_grasp_place_grasp_five_times_over_the_api(call, rig) -> None:
    sup, _ = rig
    truth = sup.rig.truth  # read by the test only: the API calls below touch no /sim route
    errors = []
    for k, (x, y) in enumerate(SPOTS):
        status, g = await call("grasp.start", {})
        assert status == 202, g
        g = await finish(call, "grasp.get", g["id"])
        assert g["outcome"] == "succeeded", (k, g["reason"])
        obj = truth().objects[0]
        assert obj.state == "held", (k, obj.state)
        status, held = await call("place.held", {})
        assert held["held"] is not None and held["held"]["grasp"] == g["id"]
        # A second grasp with the object in the jaws: refused, nothing moves.
        before = arm_pose(sup)
        status, body = await call("grasp.start", {})
        assert status == 409 and body["error"]["code"] == "object_held", body
        assert arm_pose(sup) == before
        status, p = await call("place.start", {"x_mm": x, "y_mm": y, "z_mm": 0.0})
        assert status == 202, p
        p = await finish(call, "place.get", p["id"])
        assert p["outcome"] == "placed", (k, p["reason"])
        await asyncio.sleep(0.2)  # a dropped object comes to rest
        obj = truth().objects[0]
        along, across = placed_error(obj.base_mm, (x, y))
        errors.append((round(along, 1), round(across, 1)))
        assert obj.state == "resting" and obj.rotation[2][2] >= UPRIGHT_COS, (k, obj)
        assert abs(along) <= ALONG_MM and across <= ACROSS_MM, (k, along, across, p)
        assert abs(obj.base_mm[2]) < 1.0  # on the table
        status, held = await call("place.held", {})
        assert held["held"] is None
    print("placed (along, across) mm:", errors)


async def test_refusals_change_nothing(call, rig) -> None:
    sup, _ = rig
    before = arm_pose(sup)
    status, body = await call("place.start", {"x_mm": 300.0, "y_mm": 50.0, "z_mm": 0.0})
    assert status == 409 and body["error"]["code"] == "nothing_held", body
    status, body = await call("place.start", {"x_mm": 300.0, "y_mm": 50.0})
    assert status == 422 and body["error"]["code"] == "missing_field", body
    status, body = await call("place.start", {})
    assert status == 409 and body["error"]["code"] == "nothing_held", body
    status, body = await call("grasp.start", {"then": "place", "x_mm": 900.0, "y_mm": 0.0,
                                              "z_mm": 0.0})  # fmt: skip
    assert status == 422 and "cannot be reached" in body["error"]["message"], body
    status, body = await call("grasp.start", {"x_mm": 300.0, "y_mm": 0.0, "z_mm": 0.0})
    assert status == 422, body
    assert arm_pose(sup) == before
    status, g = await call("grasp.start", {})
    g = await finish(call, "grasp.get", g["id"])
    assert g["outcome"] == "succeeded", g["reason"]
    before = arm_pose(sup)
    for target, why in (((900.0, 0.0, 0.0), "cannot be reached"), ((300.0, 50.0, -5.0), "")):
        status, body = await call(
            "place.start", dict(zip(("x_mm", "y_mm", "z_mm"), target, strict=True))
        )
        assert status == 422, body
        assert why in body["error"]["message"]
    assert arm_pose(sup) == before
    assert sup.rig.truth().objects[0].state == "held"


async def test_release_opens_where_the_arm_is(call, rig) -> None:
    sup, _ = rig
    status, g = await call("grasp.start", {})
    g = await finish(call, "grasp.get", g["id"])
    assert g["outcome"] == "succeeded", g["reason"]
    status, r = await call("place.release", {})
    assert status == 202, r
    r = await finish(call, "place.get", r["id"])
    assert r["outcome"] == "released" and r["kind"] == "release"
    status, held = await call("place.held", {})
    assert held["held"] is None
    await until(lambda: sup.rig.truth().objects[0].state != "held", 5, "let go")


async def test_then_place_goes_straight_on_to_a_free_spot(call, rig) -> None:
    sup, ctl = rig
    status, g = await call("grasp.start", {"then": "place"})
    assert status == 202 and g["then"] == "place", g
    g = await finish(call, "grasp.get", g["id"])
    assert g["outcome"] == "succeeded", g["reason"]
    await until(lambda: ctl.then(g["id"]) is not None, 5, "the place started")
    status, g = await call("grasp.get", {"id": g["id"]})
    p = await finish(call, "place.get", g["place"])
    assert p["outcome"] == "placed", p["reason"]
    await asyncio.sleep(0.2)
    obj = sup.rig.truth().objects[0]
    along, across = placed_error(obj.base_mm, p["target_mm"])
    assert obj.state == "resting" and abs(along) <= ALONG_MM and across <= ACROSS_MM
    # A free spot: on the table, clear of the post the object stood on.
    assert p["target_mm"][2] == 0.0
    assert math.hypot(p["target_mm"][0] - 300.0, p["target_mm"][1]) >= 35.0


async def test_the_demo_runs_cycles_and_refuses_other_motion(rig) -> None:
    sup, ctl = rig
    cycles = []
    record = await run_demo(ctl, DemoRecord(3, seed=2), cycles.append)
    assert [c.cycle for c in cycles] == [1, 2, 3]
    truth = sup.rig.truth().objects[0]
    for c in cycles:
        assert c.succeeded, c
    last = cycles[-1].target_mm
    assert truth.state == "resting" and last is not None
    along, across = placed_error(truth.base_mm, last)
    assert abs(along) <= ALONG_MM and across <= ACROSS_MM
    assert record.as_dict()["succeeded"] == 3


async def test_the_demo_over_the_api_owns_the_rig_until_cancelled(call, rig) -> None:
    sup, ctl = rig
    status, d = await call("demo.start", {"cycles": 5, "seed": 3})
    assert status == 202 and d["cycles"] == 5, d
    status, body = await call("grasp.start", {})
    assert status == 409 and body["error"]["code"] == "demo_running", body
    status, body = await call("demo.start", {"cycles": 1})
    assert status == 409 and body["error"]["code"] == "demo_running", body
    await until(lambda: ctl.demo.results and ctl.demo.results[0].wall_s > 0, 60, "a cycle")
    status, body = await call("demo.cancel", {})
    assert status == 200 and body["cancelled"] is True
    status, demo = await call("demo.get", {})
    assert demo["state"] == "cancelled" and demo["results"][0]["place_outcome"] == "placed", demo
    assert ctl.running is None and ctl.placing is None
    assert all(dev.fault is None for dev in sup.devices.values())
    status, body = await call("demo.cancel", {})
    assert body["cancelled"] is False


def test_graspd_demo_prints_each_cycle_and_a_summary(tmp_path) -> None:
    root = Path(__file__).resolve().parents[1]
    proc = subprocess.run(
        [sys.executable, "-m", "server", "demo", "--cycles", "2", "--time-scale", "0"],
        capture_output=True, text=True, timeout=300, cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(root)},
    )  # fmt: skip
    lines = proc.stdout.splitlines()
    assert [ln.split(":")[0] for ln in lines if ln.startswith("cycle")] == [
        "cycle   1/2",
        "cycle   2/2",
    ], proc.stdout + proc.stderr
    assert lines[-1].startswith("summary: 2/2 cycles succeeded"), proc.stdout
    assert "by the truth 2/2 resting upright" in lines[-1]
    assert proc.returncode == 0


async def test_the_routes_are_json_rpc_methods_too(api, rig) -> None:
    call = Caller(api, "jsonrpc")
    try:
        status, body = await call("place.start", {"x_mm": 300.0, "y_mm": 50.0, "z_mm": 0.0})
        assert status == 409, body
        status, body = await call("place.held", {})
        assert status == 200 and body == {"held": None}
        status, body = await call("demo.get", {})
        assert status == 404, body
    finally:
        await call.close()
