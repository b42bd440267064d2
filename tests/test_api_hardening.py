"""What a hostile client may send (issue 14): the Host and Origin checks, the framing headers,
the caps (batch, websockets, connections) and timeouts, and requests that used to give a 500
or no reply at all. Every refusal is JSON and changes nothing."""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from collections.abc import AsyncIterator
from typing import Any

import api_support
import pytest
from aiohttp import ClientSession, WSMsgType, WSServerHandshakeError
from api_support import AUTH, TOKEN, reply_to, settings

from server.api import listen
from server.api.app import make_app

make_client_fixture = api_support.make_client_fixture
rig_fixture = api_support.rig_fixture
api_fixture = api_support.api_fixture


def assert_json_error(status: int, body: Any, code: str | None = None) -> None:
    assert status >= 400 and set(body) == {"error"}, body
    assert set(body["error"]) == {"code", "message"}, body
    if code is not None:
        assert body["error"]["code"] == code, body


def framed_out(headers: Any) -> bool:
    return headers.get("X-Frame-Options") == "DENY" and "frame-ancestors 'none'" in headers.get(
        "Content-Security-Policy", ""
    )


@contextlib.asynccontextmanager
async def served(rig: Any, **kw: Any) -> AsyncIterator[tuple[str, int, listen.ConnectionCap]]:
    """The API on a real port (``listen.start``, as ``graspd serve``): (host, port, cap)."""
    sup, ctl = rig
    app = make_app(sup, control=ctl, settings=settings(**kw))
    runner, site, cap = await listen.start(app, "127.0.0.1", 0)
    try:
        yield "127.0.0.1", site._server.sockets[0].getsockname()[1], cap  # type: ignore[union-attr]
    finally:
        await runner.cleanup()


async def raw(host: str, port: int, data: bytes, timeout: float = 5.0) -> tuple[int, dict, Any]:
    """Send ``data`` as is; the status, headers and JSON body of the reply."""
    reader, writer = await asyncio.open_connection(host, port)
    try:
        writer.write(data)
        async with asyncio.timeout(timeout):
            head = await reader.readuntil(b"\r\n\r\n")
            lines = head.decode("latin-1").split("\r\n")
            headers = dict(line.split(": ", 1) for line in lines[1:] if ": " in line)
            body = await reader.readexactly(int(headers.get("Content-Length", "0")))
        return int(lines[0].split()[1]), headers, json.loads(body) if body else None
    finally:
        writer.close()


# -- Host and Origin -------------------------------------------------------------------------------


async def test_a_foreign_host_name_is_refused(rig, make_client) -> None:
    sup, ctl = rig
    client = await make_client(sup, ctl, allowed_hosts=("graspd.lab",))
    refused = ["evil.example:8080", "evil.example", "localhost.evil.example"]
    answered = ["localhost:8080", "127.0.0.1:8080", "[::1]:8080", "10.1.2.3", "graspd.lab:8080",
                "GRASPD.LAB"]  # fmt: skip
    for host, ok in [(h, False) for h in refused] + [(h, True) for h in answered]:
        resp = await client.get("/api/v1/state", headers={"Host": host})
        if ok:
            assert resp.status == 200, host
        else:
            assert resp.status == 421, host
            assert_json_error(resp.status, await resp.json(), "host_refused")
    # Before anything else: a rebound name cannot even stop the rig.
    resp = await client.post("/api/v1/stop", headers={**AUTH, "Host": "evil.example"})
    assert resp.status == 421 and not sup.estopped
    resp = await client.get("/", headers={"Host": "evil.example"})
    assert resp.status == 421 and resp.content_type == "application/json"


async def test_the_websocket_refuses_pages_from_other_origins(rig, make_client) -> None:
    sup, ctl = rig
    client = await make_client(sup, ctl, allowed_origins=("https://ops.example",))
    own = f"http://{client.host}:{client.port}"
    for origin in ("http://evil.example", f"http://evil.example:{client.port}", "null",
                   f"http://{client.host}:{client.port + 1}"):  # fmt: skip
        with pytest.raises(WSServerHandshakeError) as refused:
            await client.ws_connect("/api/v1/ws", headers={"Origin": origin})
        assert refused.value.status == 403, origin
    upgrade = {"Origin": "http://evil.example", "Connection": "Upgrade", "Upgrade": "websocket",
               "Sec-WebSocket-Version": "13", "Sec-WebSocket-Key": "x" * 22 + "=="}  # fmt: skip
    resp = await client.get("/api/v1/ws", headers=upgrade)
    assert_json_error(resp.status, await resp.json(), "origin_refused")
    for origin in (own, "https://ops.example", None):  # the dashboard, a listed one, no browser
        headers = {} if origin is None else {"Origin": origin}
        ws = await client.ws_connect("/api/v1/ws", headers=headers)
        await ws.send_json({"jsonrpc": "2.0", "id": 1, "method": "state.get"})
        assert "result" in await reply_to(ws, 1), origin
        await ws.close()


# -- framing -------------------------------------------------------------------------------------


async def test_every_response_forbids_framing(rig, make_client) -> None:
    sup, ctl = rig
    client = await make_client(sup, ctl)
    for path in ("/", "/static/js/app.js", "/api/v1/state", "/api/v1/nothing", "/static/nope.js",
                 "/api/v1/openapi.json"):  # fmt: skip
        resp = await client.get(path)
        assert framed_out(resp.headers), (path, dict(resp.headers))
    resp = await client.post("/api/v1/stop")  # 401
    assert resp.status == 401 and framed_out(resp.headers)
    page = (await client.get("/")).headers["Content-Security-Policy"]
    assert "frame-ancestors 'none'" in page and "script-src 'self'" in page


# -- what used to give a 500 or nothing ------------------------------------------------------------


async def test_former_500s_are_clear_json_errors(rig, make_client, caplog) -> None:
    sup, ctl = rig
    client = await make_client(sup, ctl)
    vergence = ctl.vergence.enabled
    cases = [
        ("GET", "/static/%00", {}, None, 404),
        ("GET", "/static/js/%00app.js", {}, None, 404),
        ("GET", "/static/" + "a" * 5000 + ".js", {}, None, 404),
        ("POST", "/api/v1/vergence", {"Authorization": "Bearer t\xe9st\xff"}, {"on": False}, 401),
        ("POST", "/api/v1/vergence", AUTH, b"[" * 100_000, 413),
        (
            "POST",
            "/api/v1/vergence",
            AUTH,
            b'{"on":' + b"[" * 30_000 + b"]" * 30_000 + b"}",
            400,
        ),
    ]
    for verb, path, headers, body, status in cases:
        kw: dict[str, Any] = {"headers": headers}
        if isinstance(body, bytes):
            kw["data"] = body
        elif body is not None:
            kw["json"] = body
        resp = await client.request(verb, path, **kw)
        assert resp.status == status, (path[:40], resp.status, await resp.text())
        assert resp.content_type == "application/json"
        text = await resp.text()
        assert "Traceback" not in text
        assert_json_error(resp.status, json.loads(text))
    assert not [r for r in caplog.records if r.levelname == "ERROR" and "handler_failed" in
                r.getMessage()]  # fmt: skip
    assert ctl.vergence.enabled == vergence  # nothing was applied


async def test_deeply_nested_json_on_the_websocket_gets_a_reply(api) -> None:
    ws = await api.ws_connect("/api/v1/ws")
    await ws.send_str("[" * 20_000 + "]" * 20_000)
    reply = json.loads((await ws.receive(timeout=10)).data)
    assert reply["error"]["code"] == -32700 and reply["error"]["data"]["code"] == "too_deep"
    params = '{"jsonrpc":"2.0","id":7,"method":"state.get","params":' + "[" * 20_000
    await ws.send_str(params + "]" * 20_000 + "}")
    reply = json.loads((await ws.receive(timeout=10)).data)
    assert reply["error"]["data"]["code"] == "too_deep"
    await ws.send_json({"jsonrpc": "2.0", "id": 8, "method": "state.get"})
    assert "result" in await reply_to(ws, 8)  # the session goes on
    await ws.close()


async def test_the_servers_own_400s_are_json(rig) -> None:
    async with served(rig) as (host, port, _):
        for data in (
            b"GARBAGE\r\n\r\n",
            b"GET /api/v1/state HTTP/1.1\r\nHost: 127.0.0.1\r\nBad Header\r\n\r\n",
            b"GET /api/v1/state HTTP/1.1\r\nHost: 127.0.0.1\r\nX: " + b"a" * 10_000 + b"\r\n\r\n",
            b"GET /\x00 HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n",
        ):
            status, headers, body = await raw(host, port, data)
            assert 400 <= status < 500, (data[:30], status)
            assert headers["Content-Type"].startswith("application/json"), headers
            assert_json_error(status, body)
            assert headers.get("X-Frame-Options") == "DENY"


# -- caps and timeouts -----------------------------------------------------------------------------


async def test_a_batch_is_capped(rig, make_client) -> None:
    sup, ctl = rig
    client = await make_client(sup, ctl, max_batch=10)
    ws = await client.ws_connect("/api/v1/ws")
    batch = [{"jsonrpc": "2.0", "id": k, "method": "state.get"} for k in range(11)]
    await ws.send_json(batch)
    reply = json.loads((await ws.receive(timeout=10)).data)
    assert reply["error"]["code"] == -32600, reply
    assert reply["error"]["data"] == {"status": 413, "code": "batch_too_large"}
    await ws.send_json(batch[:10])
    replies = json.loads((await ws.receive(timeout=10)).data)
    assert [r["id"] for r in replies] == list(range(10))
    # A message beyond the size limit (a 4000-request batch) ends the connection: 1009.
    await ws.send_json([batch[0]] * 4000)
    msg = await ws.receive(timeout=10)
    assert msg.type in (WSMsgType.CLOSE, WSMsgType.CLOSED, WSMsgType.CLOSING), msg
    assert ws.close_code == 1009


async def test_websockets_are_capped_with_room_kept_for_the_token(rig, make_client) -> None:
    sup, ctl = rig
    client = await make_client(sup, ctl, max_websockets=3, websocket_reserve=1)
    anon = [await client.ws_connect("/api/v1/ws") for _ in range(2)]
    with pytest.raises(WSServerHandshakeError) as full:
        await client.ws_connect("/api/v1/ws")
    assert full.value.status == 503
    operator = await client.ws_connect("/api/v1/ws", headers=AUTH)  # the reserved place
    with pytest.raises(WSServerHandshakeError):
        await client.ws_connect("/api/v1/ws", headers=AUTH)
    await operator.send_json({"jsonrpc": "2.0", "id": 1, "method": "rig.stop",
                              "params": {"reason": "test"}})  # fmt: skip
    assert "result" in await reply_to(operator, 1) and sup.estopped
    for ws in [*anon, operator]:
        await ws.close()
    later = await client.ws_connect("/api/v1/ws")  # places free again
    await later.close()


async def test_idle_connections_are_capped_and_timed_out(rig) -> None:
    async with served(rig, max_connections=20, header_timeout_s=1.0) as (host, port, cap):
        idle = []
        for _ in range(60):
            reader, writer = await asyncio.open_connection(host, port)
            writer.write(b"GET /api/v1/state HTTP/1.1\r\nHost: 127.0.0.1\r\n")  # never ends
            idle.append((reader, writer))
        await asyncio.sleep(0.2)
        assert cap.open <= 20 and cap.evicted >= 40
        # The operator gets in at once, past all of them.
        t0 = time.perf_counter()
        async with ClientSession() as session:
            resp = await session.post(f"http://{host}:{port}/api/v1/stop", headers=AUTH,
                                      json={"reason": "idle flood"})  # fmt: skip
            assert resp.status == 200
        assert time.perf_counter() - t0 < 1.0
        assert rig[0].estopped
        # And the idle ones that were kept are cut after the header timeout.
        await asyncio.sleep(1.6)
        closed = 0
        for reader, writer in idle:
            with contextlib.suppress(OSError, TimeoutError):
                async with asyncio.timeout(0.5):
                    await reader.read()  # EOF, or an error reply first and then EOF
                closed += reader.at_eof()
            writer.close()
        assert closed == len(idle) and cap.open == 0


async def test_a_body_that_never_arrives_gets_408(rig) -> None:
    async with served(rig, body_timeout_s=0.5) as (host, port, _):
        head = (f"POST /api/v1/vergence HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                f"Authorization: Bearer {TOKEN}\r\nContent-Type: application/json\r\n"
                "Content-Length: 100\r\n\r\n{").encode()  # fmt: skip
        t0 = time.perf_counter()
        status, _, body = await raw(host, port, head)
        assert status == 408 and 0.4 < time.perf_counter() - t0 < 3.0
        assert_json_error(status, body, "timeout")
