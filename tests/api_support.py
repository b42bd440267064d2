"""Fixtures and helpers for the API tests (no tests here).

Fixtures (each test module binds them by their ``*_fixture`` names, which no argument shadows):
``rig``: the embedded simulated rig at time_scale 0 under a Supervisor and ControlService,
as in tests/test_grasp_daemon.py. ``api``: an aiohttp test client over ``make_app``. ``Caller``
calls an endpoint by its method name over either transport and answers ``(status, body)``
alike: REST's status and JSON, or JSON-RPC's result (200) or its error's ``data.status``.
"""

from __future__ import annotations

import asyncio
import dataclasses
import itertools
import json
import re
from typing import Any

import pytest
from aiohttp import ClientWebSocketResponse, WSMsgType
from aiohttp.test_utils import TestClient
from conftest import wait_ready
from rig_support import embedded_daemon, fast_config

from server.api.app import make_app, registry
from server.api.settings import ApiSettings
from server.daemon.control import ControlService
from server.daemon.supervisor import Supervisor

TOKEN = "test-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
TRANSPORTS = ("rest", "jsonrpc")
REGISTRY = registry()


async def ready(sup: Supervisor, timeout: float = 30.0) -> None:
    await wait_ready(sup, timeout)


@pytest.fixture(name="rig")
async def rig_fixture():
    cfg = fast_config()
    cfg.devices["arm"] = dataclasses.replace(cfg.devices["arm"], move_timeout_s=3.0)
    async with embedded_daemon(cfg) as rig:
        yield rig


def settings(**kw: Any) -> ApiSettings:
    return ApiSettings(**{"token": TOKEN, **kw})


@pytest.fixture(name="make_client")
def make_client_fixture(aiohttp_client):
    """``await make_client(sup, ctl, **settings)``: a test client over a fresh app."""

    async def make(sup: Supervisor, ctl: ControlService | None = None, **kw: Any) -> TestClient:
        client: TestClient = await aiohttp_client(
            make_app(sup, control=ctl, settings=settings(**kw))
        )
        return client

    return make


@pytest.fixture(name="api")
async def api_fixture(rig, make_client):
    sup, ctl = rig
    return await make_client(sup, ctl)


def rest_path(method: str, params: dict[str, Any]) -> tuple[str, str, dict[str, Any]]:
    """Verb, URL and the remaining parameters for ``method``."""
    e = REGISTRY.get(method)
    assert e is not None and e.path is not None and e.verb is not None, method
    rest = dict(params)
    path = re.sub(r"{(\w+)}", lambda m: str(rest.pop(m.group(1))), e.path)
    return e.verb, f"/api/v1/{path}", rest


class Caller:
    """Call endpoints by method name over ``transport``, with or without the token."""

    def __init__(self, client: TestClient, transport: str) -> None:
        self.client = client
        self.transport = transport
        self._ws: dict[bool, ClientWebSocketResponse] = {}
        self._ids = itertools.count(1)

    async def __call__(
        self, method: str, params: dict[str, Any] | None = None, *, auth: bool = True
    ) -> tuple[int, Any]:
        params = params or {}
        if self.transport == "rest":
            return await self.rest(method, params, auth=auth)
        return await self.rpc(method, params, auth=auth)

    async def rest(self, method: str, params: dict[str, Any], *, auth: bool) -> tuple[int, Any]:
        verb, url, rest = rest_path(method, params)
        headers = AUTH if auth else {}
        if verb == "GET" or verb == "DELETE":
            query = {k: json.dumps(v) if isinstance(v, bool) else str(v) for k, v in rest.items()}
            resp = await self.client.request(verb, url, params=query, headers=headers)
        else:
            resp = await self.client.request(verb, url, json=rest, headers=headers)
        body = await resp.json()
        if resp.status >= 400:
            assert set(body) == {"error"} and set(body["error"]) == {"code", "message"}, body
        return resp.status, body

    async def socket(self, auth: bool) -> ClientWebSocketResponse:
        if auth not in self._ws:
            self._ws[auth] = await self.client.ws_connect(
                "/api/v1/ws", headers=AUTH if auth else {}
            )
        return self._ws[auth]

    async def rpc(self, method: str, params: dict[str, Any], *, auth: bool) -> tuple[int, Any]:
        ws = await self.socket(auth)
        id_ = next(self._ids)
        await ws.send_json({"jsonrpc": "2.0", "id": id_, "method": method, "params": params})
        reply = await reply_to(ws, id_)
        if "error" in reply:
            error = reply["error"]
            assert set(error) == {"code", "message", "data"}, error
            data = error["data"]
            # The same body as REST's, so that tests compare them alike.
            return data["status"], {"error": {"code": data["code"], "message": error["message"]}}
        return 200, reply["result"]

    def ok(self, method: str) -> int:
        """The success status of ``method`` here: REST's own (202 ...), JSON-RPC's 200."""
        return success(method) if self.transport == "rest" else 200

    async def close(self) -> None:
        for ws in self._ws.values():
            await ws.close()


async def reply_to(ws: ClientWebSocketResponse, id_: Any, timeout: float = 30.0) -> dict[str, Any]:
    """The reply with ``id_``, skipping notifications."""
    async with asyncio.timeout(timeout):
        while True:
            msg = await ws.receive()
            assert msg.type == WSMsgType.TEXT, msg
            data = json.loads(msg.data)
            if isinstance(data, dict) and "method" in data:
                continue
            if isinstance(data, list) or data.get("id") == id_:
                return data


def success(method: str) -> int:
    e = REGISTRY.get(method)
    assert e is not None
    return e.status if e.path is not None else 200


async def read_parts(resp: Any, n: int, timeout: float = 10.0) -> list[bytes]:
    """The first ``n`` JPEGs of a multipart/x-mixed-replace response."""
    ctype = resp.headers["Content-Type"]
    m = re.search(r"boundary=([^;\s]+)", ctype)
    assert ctype.startswith("multipart/x-mixed-replace") and m, ctype
    boundary = b"--" + m.group(1).encode()
    parts = []
    async with asyncio.timeout(timeout):
        while len(parts) < n:
            line = await resp.content.readline()
            if not line.strip():
                continue
            assert line.rstrip(b"\r\n") == boundary, line
            headers = {}
            while (h := await resp.content.readline()).strip():
                k, _, v = h.decode().partition(":")
                headers[k.strip().lower()] = v.strip()
            assert headers["content-type"] == "image/jpeg"
            parts.append(await resp.content.readexactly(int(headers["content-length"])))
    return parts
