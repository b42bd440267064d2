"""Websocket telemetry: snapshot then changes, rates, pushed events, slow clients, shutdown."""

from __future__ import annotations

import asyncio
import base64
import json
import os
import socket
import struct
import time
from typing import Any

import api_support
import pytest
from aiohttp import WSMsgType
from api_support import AUTH, reply_to
from conftest import until

from server.api import telemetry
from server.api.context import API_STATE
from server.api.errors import dumps
from server.api.messages import StateUpdate
from server.api.telemetry import _StateUpdateText, merge_patch, pick

pytestmark = pytest.mark.slow  # `make test-fast` leaves this file out

# The shared fixtures, bound under names that no test argument shadows.
api_fixture = api_support.api_fixture
make_client_fixture = api_support.make_client_fixture
rig_fixture = api_support.rig_fixture


async def subscribe(ws: Any, id_: int = 1, **params: Any) -> dict[str, Any]:
    await ws.send_json({"jsonrpc": "2.0", "id": id_, "method": "subscribe", "params": params})
    return await reply_to(ws, id_)


async def collect(ws: Any, seconds: float, method: str | None = None) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    deadline = time.monotonic() + seconds
    while (left := deadline - time.monotonic()) > 0:
        try:
            msg = await ws.receive(timeout=left)
        except TimeoutError:
            break
        assert msg.type == WSMsgType.TEXT, msg
        data = json.loads(msg.data)
        if method is None or data.get("method") == method:
            out.append(data)
    return out


def test_merge_patch_and_pick() -> None:
    old = {"a": 1, "b": {"c": 2, "d": 3}, "e": [1], "gone": 0}
    new = {"a": 1, "b": {"c": 2, "d": 4}, "e": [1, 2], "f": None}
    assert merge_patch(old, new) == {"b": {"d": 4}, "e": [1, 2], "f": None, "gone": None}
    assert merge_patch(new, new) == {}
    state = {"devices": {"arm": {"position": {"x": 1}, "state": "ready"}}, "estop": {"x": 0}}
    assert pick(state, ["devices.arm.position", "estop"]) == {
        "devices": {"arm": {"position": {"x": 1}}},
        "estop": {"x": 0},
    }


async def test_a_snapshot_then_at_least_15_updates_a_second(api) -> None:
    ws = await api.ws_connect("/api/v1/ws")
    reply = await subscribe(ws, topics=["state"])
    assert reply["result"] == {"topics": ["state"], "rate_hz": 20.0, "fields": None}
    first = json.loads((await ws.receive(timeout=5)).data)
    assert first["method"] == "notify_snapshot"
    snap = first["params"]
    assert snap["topic"] == "state" and len(snap["data"]["devices"]) == 6
    assert snap["data"]["control"]["vergence"] is True

    t0 = time.monotonic()
    updates = await collect(ws, 2.0, "notify_state_update")
    rate = len(updates) / (time.monotonic() - t0)
    assert rate >= 15, rate
    seqs = [u["params"]["seq"] for u in updates]
    assert seqs == list(range(1, len(seqs) + 1))  # no gaps
    times = [u["params"]["time"] for u in updates]
    assert times == sorted(times) and times[0] >= snap["time"]
    assert all(u["params"]["changes"] for u in updates)
    assert all("time" not in u["params"]["changes"] for u in updates)
    await ws.close()


def test_a_state_update_encoded_once_is_each_clients_own_message() -> None:
    # A value that looks like the spliced field must not confuse the splice.
    changes = {"devices": {"arm": {"state": '"seq":-1,', "x": 1.5}}, "estop": None}
    text = _StateUpdateText(1765700000.25, changes)
    for seq in (1, 2, 17, 123456):
        assert text.for_seq(seq) == dumps(StateUpdate(1765700000.25, seq, changes).notification())


def apply_patch(target: Any, patch: Any) -> Any:
    """RFC 7396, as a client applies it."""
    if not isinstance(patch, dict):
        return patch
    out = dict(target) if isinstance(target, dict) else {}
    for key, value in patch.items():
        if value is None:
            out.pop(key, None)
        else:
            out[key] = apply_patch(out.get(key), value)
    return out


async def test_clients_sharing_a_patch_each_reach_the_same_state(api, monkeypatch) -> None:
    # Clients with the same subscription share one computed patch per tick: each must still
    # get its own gap-free seq, and its snapshot plus its patches must be the daemon's state
    # at each update's time, the same for every client.
    encoded = []

    class Counting(_StateUpdateText):
        def __init__(self, t: float, changes: dict[str, Any]) -> None:
            encoded.append(t)
            super().__init__(t, changes)

    monkeypatch.setattr(telemetry, "_StateUpdateText", Counting)
    fields = ["devices.camera_left.frames", "estop"]
    clients = [await api.ws_connect("/api/v1/ws") for _ in range(6)]
    snaps = []
    for i, ws in enumerate(clients):
        await subscribe(ws, topics=["state"], fields=fields if i % 3 == 2 else None)
        snaps.append(json.loads((await ws.receive(timeout=5)).data)["params"]["data"])
    streams = await asyncio.gather(*(collect(ws, 1.5, "notify_state_update") for ws in clients))
    by_time: dict[tuple[bool, float], Any] = {}
    for i, (snap, updates) in enumerate(zip(snaps, streams, strict=True)):
        assert len(updates) >= 15, (i, len(updates))
        assert [u["params"]["seq"] for u in updates] == list(range(1, len(updates) + 1))
        view = snap
        for u in updates:
            view = apply_patch(view, u["params"]["changes"])
            view.pop("time", None)
            key = (i % 3 == 2, u["params"]["time"])
            assert by_time.setdefault(key, view) == view, (i, key)
    shared = [k for k in by_time if not k[0]]
    assert len(shared) >= 15  # the whole-state clients met at many ticks
    # One patch per group and tick (two groups here), not one per client.
    assert len(encoded) <= sum(map(len, streams)) / 2, (len(encoded), sum(map(len, streams)))
    for ws in clients:
        await ws.close()


async def test_fields_and_a_per_client_rate(api) -> None:
    slow = await api.ws_connect("/api/v1/ws")
    fast = await api.ws_connect("/api/v1/ws")
    reply = await subscribe(slow, topics=["state"], fields=["devices.camera_left.frames", "estop"],
                            rate_hz=5.0)  # fmt: skip
    assert reply["result"]["rate_hz"] == 5.0
    snap = json.loads((await slow.receive(timeout=5)).data)["params"]["data"]
    assert set(snap) == {"devices", "estop"} and set(snap["devices"]) == {"camera_left"}
    reply = await subscribe(fast, topics=["state"], rate_hz=50.0)
    assert reply["result"]["rate_hz"] == 20.0  # capped at the daemon's rate
    slow_updates, fast_updates = await asyncio.gather(
        collect(slow, 2.0, "notify_state_update"), collect(fast, 2.0, "notify_state_update")
    )
    assert 6 <= len(slow_updates) <= 12, len(slow_updates)
    assert len(fast_updates) >= 30
    for u in slow_updates:
        assert set(u["params"]["changes"]) <= {"devices", "estop"}

    reply = await subscribe(slow, 7, topics=["state"], fields=["devices.nope"])
    assert reply["error"]["code"] == -32602
    reply = await subscribe(slow, 8, topics=["weather"])
    assert reply["error"]["code"] == -32602
    await slow.send_json({"jsonrpc": "2.0", "id": 9, "method": "unsubscribe"})
    assert (await reply_to(slow, 9))["result"] == {"topics": []}
    await asyncio.sleep(0.2)
    assert await collect(slow, 0.4, "notify_state_update") == []
    await slow.close()
    await fast.close()


async def test_grasp_events_and_faults_are_pushed(api, rig) -> None:
    ws = await api.ws_connect("/api/v1/ws", headers=AUTH)
    await subscribe(ws, topics=["grasp", "events"])
    snaps = [json.loads((await ws.receive(timeout=5)).data) for _ in range(2)]
    by_topic = {s["params"]["topic"]: s["params"]["data"] for s in snaps}
    assert by_topic["grasp"] is None and isinstance(by_topic["events"], list)

    await ws.send_json({"jsonrpc": "2.0", "id": 2, "method": "grasp.start"})
    seen: list[dict[str, Any]] = []
    async with asyncio.timeout(60):
        while not any(m.get("method") == "notify_grasp_outcome" for m in seen):
            seen.append(json.loads((await ws.receive()).data))
    methods = [m.get("method") for m in seen]
    assert "notify_grasp_started" in methods and "notify_device_state" in methods
    started = next(m for m in seen if m.get("method") == "notify_grasp_started")["params"]
    outcome = next(m for m in seen if m.get("method") == "notify_grasp_outcome")["params"]
    assert outcome["id"] == started["id"] and outcome["outcome"] is not None
    reps = [m["params"] for m in seen if m.get("method") == "notify_grasp_repetition"]
    assert len(reps) == outcome["repetitions"]
    for rep in reps:
        assert rep["id"] == started["id"]
        assert len(rep["estimate_mm"]) == len(rep["command_mm"]) == len(rep["error_mm"]) == 3
    moving = [m["params"] for m in seen if m.get("method") == "notify_device_state"]
    assert any(e["device"] == "arm" and e["state"] == "moving" for e in moving)

    await ws.send_json({"jsonrpc": "2.0", "id": 3, "method": "rig.stop"})
    faults: list[dict[str, Any]] = []
    async with asyncio.timeout(10):
        while len({f["device"] for f in faults}) < 4:
            m = json.loads((await ws.receive()).data)
            if m.get("method") == "notify_fault":
                faults.append(m["params"])
    assert {f["device"] for f in faults} == {"ptu_left", "ptu_right", "stand", "arm"}
    assert all("emergency stop" in f["message"] for f in faults)
    await ws.close()


def _frame(text: str) -> bytes:
    """One masked text frame, as a client must send it."""
    data = text.encode()
    mask = os.urandom(4)
    n = len(data)
    head = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else bytes([0xFE]) + struct.pack("!H", n))
    return head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data))


async def test_a_client_that_never_reads_is_dropped_while_another_keeps_receiving(
    rig, make_client
) -> None:

    sup, ctl = rig
    # No heartbeat: the bounded queue alone must find the client out.
    client = await make_client(sup, ctl, heartbeat_s=None, client_queue=32)
    telemetry = client.app[API_STATE].telemetry
    good = await client.ws_connect("/api/v1/ws")
    await subscribe(good, topics=["state"])

    loop = asyncio.get_running_loop()
    raw = socket.socket()
    raw.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # a small window: fills fast
    raw.setblocking(False)
    await loop.sock_connect(raw, (client.host, client.port))
    key = base64.b64encode(os.urandom(16)).decode()
    await loop.sock_sendall(
        raw,
        (
            f"GET /api/v1/ws HTTP/1.1\r\nHost: {client.host}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
            "Sec-WebSocket-Version: 13\r\n\r\n"
        ).encode(),
    )
    assert (await loop.sock_recv(raw, 12)).startswith(b"HTTP/1.1 101")
    await until(lambda: len(telemetry.clients) == 2, what="both clients connected")
    stalled = next(c for c in telemetry.clients if c.ws is not good and c.state is None)
    subscribe_text = json.dumps(
        {"jsonrpc": "2.0", "id": 0, "method": "subscribe", "params": {"topics": ["state"]}}
    )
    # It asks for a lot (replies of a few kB each) and then reads nothing at all.
    flood = b"".join(
        _frame(json.dumps({"jsonrpc": "2.0", "id": i, "method": "state.get"}))
        for i in range(1, 2000)
    )
    await loop.sock_sendall(raw, _frame(subscribe_text) + flood)

    t0 = time.monotonic()
    got = 0
    while stalled in telemetry.clients:
        assert time.monotonic() - t0 < 20, "the stalled client was not dropped"
        msgs = await collect(good, 0.2, "notify_state_update")
        got += len(msgs)
    assert stalled.dropped is not None and "too slow" in stalled.dropped
    # The reader kept getting its updates meanwhile, and still does.
    assert got >= int((time.monotonic() - t0) * 10)
    assert len(await collect(good, 1.0, "notify_state_update")) >= 15
    raw.close()
    await good.close()


async def test_websockets_close_1001_on_shutdown(api) -> None:
    ws = await api.ws_connect("/api/v1/ws")
    await subscribe(ws, topics=["state"])

    async def until_closed() -> Any:
        while True:
            msg = await ws.receive()
            if msg.type != WSMsgType.TEXT:
                return msg

    closed = asyncio.create_task(until_closed())
    await asyncio.sleep(0.2)
    await api.server.close()
    msg = await asyncio.wait_for(closed, 10)
    assert msg.type == WSMsgType.CLOSE and msg.data == 1001
    assert ws.closed and ws.close_code == 1001


async def test_a_silent_peer_is_closed_by_the_heartbeat(rig, make_client) -> None:
    sup, ctl = rig
    client = await make_client(sup, ctl, heartbeat_s=0.2)
    telemetry = client.app[API_STATE].telemetry
    ws = await client.ws_connect("/api/v1/ws", autoping=False)  # it never answers a ping
    await until(lambda: len(telemetry.clients) == 1)
    msgs = []
    async with asyncio.timeout(5):
        while not ws.closed:
            msg = await ws.receive()
            msgs.append(msg.type)
            if msg.type in (WSMsgType.CLOSE, WSMsgType.CLOSED, WSMsgType.ERROR):
                break
    assert WSMsgType.PING in msgs
    await until(lambda: not telemetry.clients, what="the silent client removed")
