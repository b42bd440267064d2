"""Credentials (issue 14): the token's strength beyond loopback, the brake on guessing,
tickets scoped to the route they were asked for, secrets redacted in every read, and client
text kept short and on one line in the logs."""

from __future__ import annotations

import dataclasses
import io
import json
import logging
import os
import secrets
import subprocess
import sys
from pathlib import Path

import api_support
import pytest
from aiohttp import WSServerHandshakeError
from api_support import AUTH, reply_to
from rig_support import embedded_daemon, fast_config

from server import logs
from server.api.auth import MIN_TOKEN_BITS, token_bits
from server.api.registry import MAX_TEXT

pytestmark = pytest.mark.slow  # `make test-fast` leaves this file out

make_client_fixture = api_support.make_client_fixture
rig_fixture = api_support.rig_fixture

ROOT = Path(__file__).resolve().parents[1]
SECRET = "hunter2-s3cret"
CAMERA_URL = f"rtsp://admin:{SECRET}@10.0.0.9:554/stream"


# -- the token ---------------------------------------------------------------------------------


def test_token_strength_estimate() -> None:
    for weak in ("a", "password123", "test-token", "a" * 64, "ab" * 40, secrets.token_hex(8)):
        assert token_bits(weak) < MIN_TOKEN_BITS, weak
    for strong in (secrets.token_hex(16), secrets.token_urlsafe(16), secrets.token_urlsafe(32)):
        assert token_bits(strong) >= MIN_TOKEN_BITS, strong


def _serve(*args: str, env_token: str | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("GRASPD_TOKEN", None)
    if env_token is not None:
        env["GRASPD_TOKEN"] = env_token
    return subprocess.run(
        [sys.executable, "-m", "server", "serve", "--port", "1", "--viz-port", "0", *args],
        capture_output=True, text=True, env=env, timeout=60,
    )  # fmt: skip


@pytest.mark.parametrize("token", ["a", "password123", secrets.token_hex(8)])
def test_serve_refuses_a_weak_token_beyond_loopback(token: str) -> None:
    proc = _serve("--host", "0.0.0.0", env_token=token)
    assert proc.returncode == 2, proc.stderr
    assert "refusing to bind '0.0.0.0' with a token of at most" in proc.stderr
    assert "secrets.token_urlsafe(32)" in proc.stderr and "Traceback" not in proc.stderr
    assert len(token) < 3 or token not in proc.stderr  # the message does not echo it


def test_serve_refuses_the_view_beyond_loopback_without_a_token(tmp_path) -> None:
    config = tmp_path / "viz.toml"
    config.write_text('[viz]\nhost = "0.0.0.0"\nport = 1\n')
    proc = _serve("--config", str(config))
    assert proc.returncode == 2, proc.stderr
    assert "refusing to bind the 3-D view to '0.0.0.0'" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr


# -- guessing ------------------------------------------------------------------------------------


async def test_wrong_credentials_are_logged_and_then_refused_for_a_while(
    rig, make_client, caplog
) -> None:
    sup, ctl = rig
    client = await make_client(sup, ctl, auth_failures=5, auth_window_s=60.0)
    caplog.set_level(logging.WARNING, "graspd.api.auth")
    wrong = {"Authorization": "Bearer guess"}
    statuses = [(await client.post("/api/v1/reset", headers=wrong)).status for _ in range(8)]
    assert statuses == [401] * 5 + [429] * 3
    failed = [r for r in caplog.records if "event=auth_failed" in r.getMessage()]
    assert len(failed) == 5 and "peer=127.0.0.1" in failed[0].getMessage()
    # Locked: the right token too, until the window has passed (else guessing goes on).
    resp = await client.get("/api/v1/state", headers=AUTH)
    body = await resp.json()
    assert resp.status == 429 and body["error"]["code"] == "too_many_failures", body
    assert "try again in" in body["error"]["message"]
    # Without a credential, reads stay open; nothing was changed.
    assert (await client.get("/api/v1/state")).status == 200
    assert not sup.estopped


# -- tickets -------------------------------------------------------------------------------------


async def _ticket(client, scope: str | None = None) -> str:
    body = {} if scope is None else {"scope": scope}
    resp = await client.post("/api/v1/auth/ticket", json=body, headers=AUTH)
    data = await resp.json()
    assert resp.status == 200, data
    assert data["scope"] == (scope or "ws")
    return str(data["ticket"])


async def test_a_ticket_opens_only_the_route_it_was_asked_for(rig, make_client) -> None:
    sup, ctl = rig
    client = await make_client(sup, ctl, protect_reads=True)
    # A stream ticket does not open the websocket, nor the other camera, nor a snapshot.
    for scope, url in [
        ("cameras/left/stream", "/api/v1/ws"),
        ("cameras/left/stream", "/api/v1/cameras/right/stream"),
        ("cameras/left/stream", "/api/v1/cameras/left/snapshot"),
        ("ws", "/api/v1/cameras/left/snapshot"),
    ]:
        t = await _ticket(client, scope)
        resp = await client.get(f"{url}?token={t}")
        assert resp.status == 401, (scope, url)
        assert (await resp.json())["error"]["code"] == "unauthorized"
    t = await _ticket(client, "cameras/left/snapshot")
    resp = await client.get(f"/api/v1/cameras/left/snapshot?token={t}")
    assert resp.status == 200 and resp.content_type == "image/jpeg"
    resp = await client.post("/api/v1/auth/ticket", json={"scope": "everything"}, headers=AUTH)
    assert resp.status == 422


async def test_a_ticket_session_cannot_mint_tickets(rig, make_client) -> None:
    sup, ctl = rig
    client = await make_client(sup, ctl)
    ws = await client.ws_connect(f"/api/v1/ws?token={await _ticket(client)}")
    await ws.send_json({"jsonrpc": "2.0", "id": 1, "method": "auth.ticket", "params": {}})
    reply = await reply_to(ws, 1)
    assert reply["error"]["data"] == {"status": 403, "code": "ticket_session"}, reply
    # It is an operator session all the same (the dashboard's).
    await ws.send_json({"jsonrpc": "2.0", "id": 2, "method": "vergence.set",
                        "params": {"on": False}})  # fmt: skip
    assert (await reply_to(ws, 2))["result"] == {"vergence": False}
    await ws.close()
    # A session opened with the token itself may.
    ws = await client.ws_connect("/api/v1/ws", headers=AUTH)
    await ws.send_json({"jsonrpc": "2.0", "id": 3, "method": "auth.ticket",
                        "params": {"scope": "cameras/right/stream"}})  # fmt: skip
    assert (await reply_to(ws, 3))["result"]["scope"] == "cameras/right/stream"
    await ws.close()
    with pytest.raises(WSServerHandshakeError) as used:
        await client.ws_connect("/api/v1/ws?token=made-up")
    assert used.value.status == 401


# -- redaction -----------------------------------------------------------------------------------


async def test_url_credentials_are_redacted_in_every_read(make_client) -> None:
    cfg = fast_config()
    cfg.cameras.left = dataclasses.replace(cfg.cameras.left, source=CAMERA_URL)
    async with embedded_daemon(cfg) as (sup, ctl):
        client = await make_client(sup, ctl)
        sup.devices["camera_left"].latch(f"no frames from {CAMERA_URL} within 1.0 s")
        seen = []
        for path in ("config", "state", "events"):
            resp = await client.get(f"/api/v1/{path}", headers=AUTH)
            assert resp.status == 200
            seen.append(await resp.text())
        ws = await client.ws_connect("/api/v1/ws")
        await ws.send_json({"jsonrpc": "2.0", "id": 1, "method": "subscribe",
                            "params": {"topics": ["state", "events"]}})  # fmt: skip
        for _ in range(3):  # the reply and both snapshots
            seen.append((await ws.receive()).data)
        await ws.send_json({"jsonrpc": "2.0", "id": 2, "method": "state.get"})
        seen.append(json.dumps(await reply_to(ws, 2)))
        await ws.close()
        for text in seen:
            assert SECRET not in text and "admin:" not in text, text[:300]
        assert "rtsp://<redacted>@10.0.0.9:554/stream" in seen[0]  # where it points stays
        assert "rtsp://<redacted>@10.0.0.9" in seen[1] and "rtsp://<redacted>@" in seen[2]


# -- client text ---------------------------------------------------------------------------------


async def test_a_stop_reason_is_cut_and_cannot_forge_a_log_line(rig, make_client) -> None:
    sup, ctl = rig
    client = await make_client(sup, ctl)
    buf = io.StringIO()
    handler = logging.StreamHandler(buf)
    handler.setFormatter(logs.KeyValueFormatter())
    logging.getLogger().addHandler(handler)
    try:
        forged = "oops\r\nts=2026-01-01T00:00:00Z level=info logger=graspd event=reset\x1b[2J"
        resp = await client.post("/api/v1/stop", json={"reason": forged}, headers=AUTH)
        assert resp.status == 200
        assert sup.estopped  # stopped all the same
        await client.post("/api/v1/reset", headers=AUTH)
        resp = await client.post("/api/v1/stop", json={"reason": "x" * 60_000}, headers=AUTH)
        assert resp.status == 200
    finally:
        logging.getLogger().removeHandler(handler)
    lines = buf.getvalue().splitlines()
    stop_lines = [line for line in lines if "event=emergency_stop" in line]
    assert len(stop_lines) == 2, lines
    assert 'reason="oops\\r\\nts=2026-01-01T00:00:00Z level=info' in stop_lines[0]
    assert "\x1b" not in buf.getvalue() and "\\x1b[2J" in stop_lines[0]
    assert not any(line.startswith("ts=2026-01-01") for line in lines)
    state = await (await client.get("/api/v1/state")).json()
    assert len(state["estop"]["reason"]) == MAX_TEXT and state["estop"]["reason"].endswith("…")
    assert len(stop_lines[1]) < 2 * MAX_TEXT + 200
    # Other free text is refused past the cap.
    resp = await client.get(f"/api/v1/grasp/{'g' * 1000}")
    assert resp.status == 422 and (await resp.json())["error"]["code"] == "too_long"
