"""Auth, from the outside: every mutating operation of the OpenAPI document refuses without the
token (over REST and over the websocket), a one-shot ticket works once, and ``graspd serve``
will not bind beyond 127.0.0.1 without a token."""

from __future__ import annotations

import asyncio
import os
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from aiohttp import WSServerHandshakeError
from reliability_support import MOVERS, daemon, record

from server.api.app import make_app, registry
from server.api.openapi import document
from server.api.settings import ApiSettings
from server.devices.events import DeviceState

pytestmark = pytest.mark.slow  # `make test-fast` leaves this file out

TOKEN = "reliability-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
ROOT = Path(__file__).resolve().parents[1]
REGISTRY = registry()
DOC = document(REGISTRY)


def _operations() -> list[tuple[str, str, dict[str, Any]]]:
    return [
        (verb.upper(), path, op)
        for path, ops in DOC["paths"].items()
        for verb, op in ops.items()
        if verb in ("get", "post", "put", "patch", "delete")
    ]


def _concrete(path: str, op: dict[str, Any]) -> str:
    for p in op.get("parameters", []):
        if p["in"] == "path":
            path = path.replace("{" + p["name"] + "}", str(p["schema"].get("enum", ["x"])[0]))
    return path


def test_every_operation_that_is_not_a_read_is_a_mutating_endpoint() -> None:
    writes = [(v, p, op) for v, p, op in _operations() if v != "GET"]
    assert len(writes) >= 20
    for verb, path, op in writes:
        endpoint = REGISTRY.get(op["operationId"])
        assert endpoint is not None and endpoint.mutates, (verb, path)
        assert op["security"] == [{"bearer": []}], (verb, path)  # documented: token only


async def test_every_mutating_operation_refuses_without_the_token(aiohttp_client) -> None:
    async with daemon() as (sup, ctl):
        # Every wrong credential is counted: let them all in, to see each one refused.
        settings = ApiSettings(TOKEN, auth_failures=10_000)
        client = await aiohttp_client(make_app(sup, control=ctl, settings=settings))
        moved: list[Any] = []
        sup.bus.subscribe(
            lambda e: moved.append(e) if e.device in MOVERS and e.state == DeviceState.MOVING
            else None
        )  # fmt: skip
        ctl.set_vergence(False)
        await asyncio.sleep(0.3)
        moved.clear()
        refused = 0
        for verb, path, op in _operations():
            if verb == "GET":
                continue
            url = _concrete(path, op)
            for headers in ({}, {"Authorization": "Bearer wrong"}, {"Authorization": "Basic x"}):
                resp = await client.request(verb, url, json={}, headers=headers)
                body = await resp.json()
                assert (resp.status, body["error"]["code"]) == (401, "unauthorized"), (verb, url)
                refused += 1
        # The same methods over the websocket, as a session opened without the token.
        ws = await client.ws_connect("/api/v1/ws")
        mutating = [e.method for e in REGISTRY if e.mutates]
        for i, method in enumerate(mutating):
            await ws.send_json({"jsonrpc": "2.0", "id": i, "method": method, "params": {}})
            reply = await ws.receive_json(timeout=10)
            while "method" in reply:
                reply = await ws.receive_json(timeout=10)
            assert reply["error"]["data"]["status"] == 401, (method, reply)
            refused += 1
        await ws.close()
        assert not moved and not sup.estopped and not ctl.grasps()
        assert sup.snapshot()["ready"]
        record("auth", {"check": "mutating operations without the token (REST ×3 credentials, "
                        "websocket)", "requests": refused, "refused": refused})  # fmt: skip


async def test_a_ticket_works_once(aiohttp_client) -> None:
    async with daemon(vergence=False) as (sup, ctl):
        settings = ApiSettings(TOKEN, protect_reads=True, ticket_ttl_s=30.0)
        client = await aiohttp_client(make_app(sup, control=ctl, settings=settings))

        async def ticket(scope: str = "ws") -> str:
            resp = await client.post("/api/v1/auth/ticket", json={"scope": scope}, headers=AUTH)
            assert resp.status == 200
            return str((await resp.json())["ticket"])

        # The websocket: the first use opens an authorised session, the second is refused.
        t = await ticket()
        ws = await client.ws_connect(f"/api/v1/ws?token={t}")
        await ws.send_json({"jsonrpc": "2.0", "id": 1, "method": "vergence.set",
                            "params": {"on": False}})  # fmt: skip
        reply = await ws.receive_json(timeout=10)
        assert reply.get("result") == {"vergence": False}, reply
        await ws.close()
        with pytest.raises(WSServerHandshakeError) as refused:
            await client.ws_connect(f"/api/v1/ws?token={t}")
        assert refused.value.status == 401
        # A camera snapshot alike; and a ticket used on one route is gone for the others.
        t = await ticket("cameras/left/snapshot")
        assert (await client.get(f"/api/v1/cameras/left/snapshot?token={t}")).status == 200
        assert (await client.get(f"/api/v1/cameras/left/snapshot?token={t}")).status == 401
        with pytest.raises(WSServerHandshakeError):
            await client.ws_connect(f"/api/v1/ws?token={t}")
        # Reads are protected here: a made-up ticket is refused too.
        assert (await client.get("/api/v1/cameras/left/snapshot?token=made-up")).status == 401
        record("auth", {"check": "one-shot ticket: websocket, snapshot, reuse across routes",
                        "requests": 6, "refused": 4})  # fmt: skip


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize("host", ["0.0.0.0", "::"])
def test_serve_refuses_to_bind_beyond_loopback_without_a_token(tmp_path, host) -> None:
    port = _free_port()
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("GRASPD_TOKEN", None)
    proc = subprocess.run(
        [sys.executable, "-m", "server", "serve", "--host", host, "--port", str(port),
         "--viz-port", "0"],
        capture_output=True, text=True, env=env, cwd=tmp_path, timeout=60,
    )  # fmt: skip
    assert proc.returncode != 0
    assert f"refusing to bind {host!r} without a token" in proc.stderr, proc.stderr
    assert "GRASPD_TOKEN" in proc.stderr and "Traceback" not in proc.stderr
    # It stopped before listening at all.
    with socket.socket() as s:
        s.settimeout(1.0)
        assert s.connect_ex(("127.0.0.1", port)) != 0
    record("auth", {"check": f"graspd serve --host {host} without a token",
                    "requests": 1, "refused": 1, "exit_code": proc.returncode})  # fmt: skip
