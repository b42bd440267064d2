"""Every endpoint on the embedded simulated rig, over REST and JSON-RPC alike."""

from __future__ import annotations

import asyncio

import api_support
import pytest
from api_support import AUTH, TRANSPORTS, Caller, ready

from server.daemon.config import DaemonConfig
from server.daemon.supervisor import Supervisor

pytestmark = pytest.mark.slow  # `make test-fast` leaves this file out

# The shared fixtures, bound under names that no test argument shadows.
api_fixture = api_support.api_fixture
make_client_fixture = api_support.make_client_fixture
rig_fixture = api_support.rig_fixture


@pytest.fixture(params=TRANSPORTS)
async def call(request, api):
    caller = Caller(api, request.param)
    yield caller
    await caller.close()


def error_code(body) -> str:
    return body["error"]["code"]


async def test_reads(call, rig) -> None:
    sup, _ = rig
    status, state = await call("state.get")
    assert status == 200 and state["ready"] and len(state["devices"]) == 6
    assert state["control"]["vergence"] is True and state["control"]["grasp"] is None

    sup.config.server.token = "s3cret-in-config"
    status, config = await call("config.get")
    assert status == 200 and config["server"]["token"] == "<redacted>"
    assert "s3cret" not in str(config)

    status, events = await call("events.list", {"since": 0})
    assert status == 200 and any(e["device"] == "arm" for e in events["events"])
    status, events = await call("events.list", {"since": 4e9})
    assert status == 200 and events["events"] == []

    status, grasps = await call("grasp.list")
    assert (status, grasps) == (200, {"grasps": []})
    status, truth = await call("sim.truth")
    assert status == 200
    assert truth["object"]["base_mm"] == pytest.approx([300.0, 0.0, 40.0], abs=0.01)
    status, faults = await call("sim.faults")
    assert status == 200 and set(faults["faults"]) >= {"arm", "camera_left"}


async def test_jog_every_device_with_command_results(call, rig) -> None:
    sup, _ = rig
    status, _ = await call("vergence.set", {"on": False})  # else it re-centres the heads
    assert status == 200

    status, r = await call("ptu.move_by", {"side": "left", "pan_deg": 0.5})
    assert status == 200 and r["clipped"] == [] and r["interrupted"] is False
    assert set(r) == {"requested", "sent", "clipped", "interrupted", "reached"}
    pan = sup.devices["ptu_left"].position()["pan_deg"]
    assert abs(pan - r["sent"]["pan_deg"]) < 0.06  # one position is 0.0514°
    assert r["reached"]["pan_deg"] == pytest.approx(pan)
    # Beyond the unit's ±159°: clipped by the driver, the result says so.
    status, r = await call("ptu.move_to", {"side": "right", "pan_deg": 200.0, "tilt_deg": 0.0})
    assert status == 200 and r["clipped"] == ["pan_deg"] and r["sent"]["pan_deg"] < 159.1

    status, r = await call("stand.move_by", {"height_mm": 2.5})
    assert status == 200 and r["sent"] == {"height_mm": 2.5}
    status, r = await call("stand.move_to", {"height_mm": 1500.0})  # travel is 800 mm
    assert status == 200 and r["clipped"] == ["height_mm"] and r["sent"]["height_mm"] == 800.0

    pose = sup.devices["arm"].position()
    status, r = await call("arm.move_by", {"dz_mm": 5.0})
    assert status == 200 and r["sent"] == {"dx_mm": 0.0, "dy_mm": 0.0, "dz_mm": 5.0}
    target = {"x_mm": pose["x_mm"], "y_mm": pose["y_mm"], "z_mm": pose["z_mm"]}
    status, r = await call("arm.move_to", target)
    assert status == 200 and r["sent"]["z_mm"] == pytest.approx(pose["z_mm"], abs=0.1)
    # Outside the workspace: refused before sending, and the arm has not moved.
    before = sup.devices["arm"].position()
    status, body = await call("arm.move_to", {"x_mm": 1000.0, "y_mm": 0.0, "z_mm": 50.0})
    assert status == 422 and error_code(body) == "out_of_range"
    assert sup.devices["arm"].position() == before

    status, r = await call("jaw.set", {"mm": 50.0})
    assert status == 200 and r["clipped"] == ["jaw_mm"] and r["sent"] == {"jaw_mm": 32.0}
    status, r = await call("jaw.close")
    assert status == 200 and r["sent"] == {"jaw_mm": 0.0}
    status, r = await call("jaw.open")
    assert status == 200 and r["sent"] == {"jaw_mm": 32.0}


async def test_sim_controls(call, rig) -> None:
    sup, _ = rig
    assert sup.rig is not None
    status, body = await call("sim.object", {"x": 280.0, "y": 10.0, "z": 40.0, "shape": "box"})
    assert status == 200 and body["object"]["shape"] == "box"
    assert sup.rig.truth().objects[0].base_mm == pytest.approx((280.0, 10.0, 40.0), abs=0.01)
    status, body = await call("sim.stand", {"yaw_deg": 1.0})
    assert status == 200 and body["stand"]["yaw_rad"] == pytest.approx(0.01745, abs=1e-4)
    status, body = await call("sim.bump", {"side": "left", "pan_deg": 0.5})
    assert status == 200 and body["ptu"]["side"] == "left"
    status, body = await call("sim.set_fault", {"device": "stand", "mode": "delay",
                                                "count": 1, "delay_s": 0.0})  # fmt: skip
    assert status == 200 and body["faults"]["stand"]["mode"] == "delay"
    status, body = await call("sim.set_fault", {"device": "camera_left", "mode": "garbage"})
    assert status == 422 and error_code(body) == "invalid_value"  # a serial mode
    status, body = await call("sim.clear_faults")
    assert status == 200 and all(v is None for v in body["faults"].values())
    status, body = await call("sim.object", {"x": 280.0, "y": 0.0, "z": -5.0})
    assert status == 422 and error_code(body) == "out_of_range"
    status, body = await call("sim.stand", {})
    assert status == 422 and error_code(body) == "missing_field"


async def test_a_grasp_runs_to_its_end_and_a_second_is_refused(call) -> None:
    status, started = await call("grasp.start", {"method": "paper"})
    assert (
        status == call.ok("grasp.start")
        and started["state"] == "running"
        and started["method"] == "paper"
    )
    status, body = await call("grasp.start")
    assert status == 409 and error_code(body) == "grasp_running"
    # Jogs and homing would disturb it.
    status, body = await call("jaw.open")
    assert status == 409 and error_code(body) == "grasp_running"
    status, body = await call("rig.home")
    assert status == 409

    async with asyncio.timeout(60):
        while True:
            status, record = await call("grasp.get", {"id": started["id"]})
            assert status == 200
            if record["state"] == "done":
                break
            await asyncio.sleep(0.1)
    assert record["outcome"] in {"succeeded", "failed", "lost_target", "unreachable",
                                 "timed_out"}, record  # fmt: skip
    assert record["ended"] >= record["started"]
    status, grasps = await call("grasp.list")
    assert status == 200 and [g["id"] for g in grasps["grasps"]] == [started["id"]]
    assert grasps["grasps"][0]["repetitions"] == len(record["repetitions"])
    status, body = await call("grasp.cancel")
    assert (status, body) == (200, {"cancelled": False})


async def test_a_running_grasp_is_cancelled(call, rig) -> None:
    sup, _ = rig
    assert sup.rig is not None
    # A slow arm keeps the grasp waiting on the line, so the cancel lands mid-wait. (On
    # Python 3.11 asyncio.wait_for can swallow a cancel that coincides with its inner
    # result; at time_scale 0 replies are instant, so that race is otherwise common.)
    sup.rig.set_fault("arm", "delay", None, 0.5)
    status, started = await call("grasp.start")
    assert status == call.ok("grasp.start")
    await asyncio.sleep(0.1)
    status, body = await call("grasp.cancel")
    assert (status, body) == (200, {"cancelled": True})
    status, record = await call("grasp.get", {"id": started["id"]})
    assert record["state"] == "done" and record["outcome"] == "cancelled"
    sup.rig.clear_faults()


async def test_stop_latches_until_reset_and_home(call, rig) -> None:
    sup, ctl = rig
    status, started = await call("grasp.start")
    assert status == call.ok("grasp.start")
    status, body = await call("rig.stop", {"reason": "test"})
    assert status == 200 and body["estop"]["latched"] and body["estop"]["reason"] == "test"
    assert body["grasp_cancelled"] is True
    assert ctl.grasp(started["id"]).outcome == "faulted"
    movers = [d for d in sup.devices.values() if d.kind != "camera"]
    assert all(d.state.value == "faulted" for d in movers)
    assert ctl.vergence._held == 1  # held until the reset

    # Latched: motion, grasps and homing are refused, and nothing moves.
    before = sup.devices["arm"].position()
    for method, params in [
        ("arm.move_by", {"dz_mm": 5.0}),
        ("ptu.move_by", {"side": "left", "pan_deg": 1.0}),
        ("stand.move_by", {"height_mm": 1.0}),
        ("grasp.start", {}),
        ("rig.home", {}),
    ]:
        status, body = await call(method, params)
        assert status == 503 and error_code(body) == "not_ready", (method, body)
    assert sup.devices["arm"].position() == before
    status, state = await call("state.get")
    assert state["estop"]["latched"] and not state["ready"]
    await asyncio.sleep(0.3)
    assert sup.estopped  # nothing but reset clears it

    status, body = await call("rig.reset")
    assert status == 200 and body["estop"] == {"latched": False}
    assert ctl.vergence._held == 0
    await ready(sup)
    status, body = await call("rig.home")
    assert status == call.ok("rig.home") and isinstance(body["done"], bool)
    async with asyncio.timeout(20):
        while True:
            status, state = await call("state.get")
            if state["ready"] and not state["control"]["homing"]:
                break
            await asyncio.sleep(0.05)
    status, body = await call("arm.move_by", {"dz_mm": 2.0})
    assert status == 200


async def test_validation_refuses_bad_input_and_changes_nothing(call, rig) -> None:
    sup, _ = rig
    before = sup.devices["stand"].position()
    cases = [
        ("stand.move_by", {"height_mm": "5"}, "invalid_value"),
        ("stand.move_by", {"height_mm": True}, "invalid_value"),
        ("stand.move_by", {"height_mm": 1e6}, "out_of_range"),
        ("stand.move_by", {"heigth_mm": 5.0}, "unknown_field"),
        ("stand.move_by", {}, "missing_field"),
        ("arm.move_to", {"x_mm": 250.0, "y_mm": 0.0}, "missing_field"),
        ("ptu.move_to", {"side": "left", "pan_deg": 400.0}, "out_of_range"),
        ("grasp.start", {"method": "magic"}, "invalid_value"),
        ("vergence.set", {"on": "yes"}, "invalid_value"),
        ("vergence.set", {}, "missing_field"),
        ("jaw.set", {"mm": None}, "missing_field"),
    ]
    for method, params, code in cases:
        status, body = await call(method, params)
        assert (status, error_code(body)) == (422, code), (method, params, body)
    assert sup.devices["stand"].position() == before
    status, body = await call("grasp.get", {"id": "nope"})
    assert status == 404 and error_code(body) == "no_such_grasp"


async def test_rest_protocol_errors(api, rig) -> None:
    for resp in [
        await api.post("/api/v1/stand/move_by", data=b"{not json", headers=AUTH),
        await api.post("/api/v1/stand/move_by", data=b"[1, 2]", headers=AUTH),
    ]:
        assert resp.status == 400
        assert (await resp.json())["error"]["code"] in {"bad_json", "not_object"}
    resp = await api.get("/api/v1/nothing/here")
    assert resp.status == 404 and (await resp.json())["error"]["code"] == "not_found"
    resp = await api.get("/elsewhere")
    assert resp.status == 404 and "error" in await resp.json()
    resp = await api.delete("/api/v1/state")
    assert resp.status == 405 and (await resp.json())["error"]["code"] == "method_not_allowed"
    resp = await api.post("/api/v1/ptu/middle/move_by", json={"pan_deg": 1}, headers=AUTH)
    assert resp.status == 404  # only left and right
    resp = await api.post("/api/v1/stand/move_by", data=b"x" * 100_000, headers=AUTH)
    assert resp.status == 413 and (await resp.json())["error"]["code"] == "too_large"
    resp = await api.get("/api/v1/events", params={"since": "yesterday"})
    assert resp.status == 422 and (await resp.json())["error"]["code"] == "invalid_value"
    resp = await api.get("/api/v1/events", params={"since": "nan"})
    assert resp.status == 422
    # An empty body is no parameters at all.
    resp = await api.post("/api/v1/grasp/cancel", headers=AUTH)
    assert resp.status == 200


async def test_jsonrpc_protocol_errors(api) -> None:
    ws = await api.ws_connect("/api/v1/ws", headers=AUTH)
    cases = [
        ("{oops", -32700),
        ('{"jsonrpc": "2.0", "id": 1}', -32600),
        ('{"jsonrpc": "1.0", "id": 1, "method": "state.get"}', -32600),
        ('{"jsonrpc": "2.0", "id": 1, "method": "no.such"}', -32601),
        ('{"jsonrpc": "2.0", "id": 1, "method": "vergence.set", "params": [true]}', -32602),
        ('{"jsonrpc": "2.0", "id": 1, "method": "vergence.set", "params": {"on": 1}}', -32602),
        ('{"jsonrpc": "2.0", "id": 1, "method": "grasp.get", "params": {"id": "x"}}', 404),
        ("[]", -32600),
    ]
    for text, code in cases:
        await ws.send_str(text)
        reply = await ws.receive_json(timeout=5)
        assert reply["jsonrpc"] == "2.0" and reply["error"]["code"] == code, (text, reply)
        assert {"status", "code"} <= set(reply["error"]["data"])
    # A batch, with a notification in it (no reply for that one).
    await ws.send_json(
        [
            {"jsonrpc": "2.0", "id": "a", "method": "state.get"},
            {"jsonrpc": "2.0", "method": "vergence.set", "params": {"on": True}},
            {"jsonrpc": "2.0", "id": "b", "method": "no.such"},
        ]
    )
    replies = await ws.receive_json(timeout=5)
    assert [r["id"] for r in replies] == ["a", "b"]
    assert "result" in replies[0] and replies[1]["error"]["code"] == -32601
    await ws.close()


@pytest.mark.parametrize("transport", TRANSPORTS)
async def test_without_a_simulated_rig(make_client, transport) -> None:
    cfg = DaemonConfig()
    cfg.rig.simulated = False
    sup = Supervisor(cfg, devices=[])
    await sup.start()
    try:
        call = Caller(await make_client(sup), transport)
        for method, params in [
            ("sim.truth", {}),
            ("sim.object", {"x": 1.0, "y": 1.0, "z": 1.0}),
            ("sim.bump", {"side": "left", "pan_deg": 1.0}),
            ("sim.clear_faults", {}),
        ]:
            status, body = await call(method, params)
            assert (status, error_code(body)) == (404, "not_simulated"), method
        for method, params in [("grasp.start", {}), ("jaw.open", {}), ("vergence.set",
                                                                       {"on": True})]:  # fmt: skip
            status, body = await call(method, params)
            assert (status, error_code(body)) == (503, "not_ready"), method
        status, state = await call("state.get")
        assert status == 200 and state["control"]["vergence"] is None
        await call.close()
    finally:
        await sup.close()


async def test_a_wrong_body_never_crashes_the_daemon(api, rig) -> None:
    sup, _ = rig
    for body in [b"\xff\xfe", b"null", b'{"pan_deg": 1e999}', b'"text"', b"{" * 5000]:
        resp = await api.post("/api/v1/ptu/left/move_by", data=body, headers=AUTH)
        assert resp.status in (400, 422), body
    assert (await api.get("/api/v1/state")).status == 200
    assert not any(d.fault for d in sup.devices.values()) and not sup.estopped


@pytest.mark.parametrize("method", ["broyden", "oracle"])
async def test_every_method_of_the_tables_can_be_asked_for(call, rig, method: str) -> None:
    _, ctl = rig
    status, started = await call("grasp.start", {"method": method})
    assert status == call.ok("grasp.start") and started["method"] == method, started
    record = await asyncio.wait_for(ctl.wait(started["id"]), 60)
    assert record is not None and record.outcome is not None
    assert ctl.grasp(started["id"]).repetitions, record.reason  # it ran its loop


async def test_the_oracle_is_refused_without_a_simulated_rig(call, rig, monkeypatch) -> None:
    sup, _ = rig
    monkeypatch.setattr(sup, "rig", None)  # as on real hardware: no truth to read
    status, body = await call("grasp.start", {"method": "oracle"})
    assert status == 409 and error_code(body) == "not_simulated", body
    status, body = await call("grasp.start", {"method": "telepathy"})
    assert status == 422 and error_code(body) == "invalid_value", body
