"""Who may do what: the token on mutating routes, open reads, tickets, CORS, `graspd serve`."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

import api_support
import pytest
from api_support import AUTH, REGISTRY, TRANSPORTS, Caller, rest_path

from server.api.auth import Auth
from server.api.settings import ApiSettings
from server.daemon.config import ServerConfig

pytestmark = pytest.mark.slow  # `make test-fast` leaves this file out

# The shared fixtures, bound under names that no test argument shadows.
api_fixture = api_support.api_fixture
make_client_fixture = api_support.make_client_fixture
rig_fixture = api_support.rig_fixture

ROOT = Path(__file__).resolve().parents[1]
MUTATING = sorted(e.method for e in REGISTRY if e.mutates)


def test_every_route_that_changes_something_is_marked_mutating() -> None:
    # Reads are GETs, and every GET is a read.
    for e in REGISTRY.rest():
        assert e.mutates == (e.verb != "GET"), e.method
    assert len(MUTATING) >= 20


def sample_params(method: str) -> dict[str, Any]:
    """Parameters that would pass validation (the refusal must come before they matter)."""
    e = REGISTRY.get(method)
    assert e is not None
    out: dict[str, Any] = {}
    for p in e.params:
        if not (p.required or p.in_path or p.name in e.any_of[:1]):
            continue
        if p.choices:
            out[p.name] = p.choices[0] if p.kind == "string" else [p.choices[0]]
        elif p.kind == "number":
            out[p.name] = 1.0
        elif p.kind == "boolean":
            out[p.name] = False
        else:
            out[p.name] = "x"
    return out


@pytest.mark.parametrize("transport", TRANSPORTS)
async def test_401_on_every_mutating_route_without_the_token(api, rig, transport) -> None:
    sup, ctl = rig
    call = Caller(api, transport)
    before = (sup.devices["arm"].position(), sup.devices["stand"].position(), sup.estopped)
    for method in MUTATING:
        status, body = await call(method, sample_params(method), auth=False)
        assert (status, body["error"]["code"]) == (401, "unauthorized"), method
    assert ctl.running is None and not ctl.grasps()
    assert (sup.devices["arm"].position(), sup.devices["stand"].position(), sup.estopped) == before
    # Reads stay open, and the unauthenticated socket may subscribe.
    status, _ = await call("state.get", auth=False)
    assert status == 200
    if transport == "jsonrpc":
        status, _ = await call("subscribe", {"topics": ["events"]}, auth=False)
        assert status == 200
    await call.close()


async def test_a_wrong_token_is_refused_even_on_reads(api) -> None:
    bad = {"Authorization": "Bearer nope"}
    for verb, url in [("GET", "/api/v1/state"), ("POST", "/api/v1/stop"), ("GET", "/api/v1/ws")]:
        resp = await api.request(verb, url, headers=bad)
        assert resp.status == 401, url
    resp = await api.post("/api/v1/vergence", json={"on": True}, headers=AUTH)
    assert resp.status == 200
    lower = {"Authorization": AUTH["Authorization"].replace("Bearer", "bearer")}
    verb, url, body = rest_path("grasp.cancel", {})
    resp = await api.request(verb, url, json=body, headers=lower)
    assert resp.status == 200  # the scheme is case-insensitive, the token is not
    resp = await api.request(verb, url, json=body, headers={"Authorization": "Basic abc"})
    assert resp.status == 401


def test_tickets_are_single_use_scoped_and_expire() -> None:
    auth = Auth("t", ttl_s=30.0)
    a, b = auth.issue(), auth.issue()
    assert a != b
    assert auth.redeem(a, "ws") and not auth.redeem(a, "ws")
    assert not auth.redeem("unknown", "ws")
    expired = Auth("t", ttl_s=-1.0)
    assert not expired.redeem(expired.issue(), "ws")
    c = auth.issue("cameras/left/stream")
    assert not auth.redeem(c, "ws") and not auth.redeem(c, "cameras/left/stream")  # used up
    assert auth.redeem(b, "ws")


def test_settings_from_the_config() -> None:
    s = ApiSettings.from_server_config(ServerConfig(token="abc"))
    assert (s.token, s.protect_reads, s.cors_origins, s.telemetry_hz) == ("abc", False, (), 20.0)
    assert ApiSettings.from_server_config(ServerConfig(token="abc"), "xyz").token == "xyz"
    assert ApiSettings.from_server_config(ServerConfig()).token is None
    with pytest.raises(ValueError):
        ApiSettings(telemetry_hz=0.0)


async def test_cors_is_off_by_default(api) -> None:
    origin = {"Origin": "http://ui.example", "Access-Control-Request-Method": "POST"}
    resp = await api.options("/api/v1/grasp", headers=origin)
    assert resp.status == 405 and "Access-Control-Allow-Origin" not in resp.headers
    resp = await api.get("/api/v1/state", headers={"Origin": "http://ui.example"})
    assert resp.status == 200 and "Access-Control-Allow-Origin" not in resp.headers


async def test_cors_for_configured_origins(rig, make_client) -> None:
    sup, ctl = rig
    client = await make_client(sup, ctl, cors_origins=("http://ui.example",))
    ask = {"Origin": "http://ui.example", "Access-Control-Request-Method": "POST"}
    resp = await client.options("/api/v1/grasp", headers=ask)
    assert resp.status == 204
    assert resp.headers["Access-Control-Allow-Origin"] == "http://ui.example"
    assert "Authorization" in resp.headers["Access-Control-Allow-Headers"]
    resp = await client.get("/api/v1/state", headers={"Origin": "http://ui.example"})
    assert resp.headers["Access-Control-Allow-Origin"] == "http://ui.example"
    resp = await client.get("/api/v1/state", headers={"Origin": "http://evil.example"})
    assert "Access-Control-Allow-Origin" not in resp.headers


# -- graspd serve -------------------------------------------------------------------------------


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _serve(tmp_path: Path, *args: str, env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    environ = {**os.environ, "PYTHONPATH": str(ROOT)}
    environ.pop("GRASPD_TOKEN", None)
    environ |= env or {}
    cmd = [sys.executable, "-m", "server", "serve", *args]
    return subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=environ, cwd=tmp_path
    )


@pytest.mark.parametrize("host", ["0.0.0.0", "192.0.2.7", "example.org", ""])
def test_serve_refuses_a_non_loopback_address_without_a_token(tmp_path, host) -> None:
    proc = _serve(tmp_path, "--host", host, "--port", "1")
    _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 2
    assert "without a token" in stderr and "GRASPD_TOKEN" in stderr


def _post(port: int, path: str, token: str | None) -> int:
    req = urllib.request.Request(f"http://127.0.0.1:{port}/api/v1/{path}", data=b"{}",
                                 method="POST")  # fmt: skip
    if token:
        req.add_header("Authorization", f"Bearer {token}")
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return int(r.status)
    except urllib.error.HTTPError as e:
        return int(e.code)


def _until_up(proc: subprocess.Popen[str], port: int) -> None:
    deadline = time.monotonic() + 60
    while True:
        assert proc.poll() is None, proc.communicate()[1]
        assert time.monotonic() < deadline
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/v1/state", timeout=2) as r:
                if json.loads(r.read())["devices"]:
                    return
        except OSError:
            pass
        time.sleep(0.2)


@pytest.mark.parametrize("source", ["generated", "environment"])
def test_serve_has_a_token_always(tmp_path, source) -> None:
    port = _free_port()
    env = {"GRASPD_TOKEN": "from-env"} if source == "environment" else None
    proc = _serve(tmp_path, "--port", str(port), "--time-scale", "0.5", env=env)
    try:
        if source == "generated":
            assert proc.stdout is not None
            line = proc.stdout.readline()
            assert "API token" in line, line
            token = line.rsplit(":", 1)[1].strip()
            assert len(token) >= 24
        else:
            token = "from-env"
        _until_up(proc, port)
        assert _post(port, "grasp/cancel", None) == 401
        assert _post(port, "grasp/cancel", token) == 200
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/v1/config", timeout=5) as r:
            config = json.loads(r.read())
        assert config["server"]["token"] == "<redacted>"
        assert config["rig"]["time_scale"] == 0.5  # --time-scale reached the embedded rig
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=30)
        assert proc.returncode == 0, stderr
        if source == "environment":
            assert "from-env" not in stderr  # never logged
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


def test_serve_on_a_taken_port_says_so_in_one_line_and_prints_no_token(tmp_path) -> None:
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        proc = _serve(tmp_path, "--port", str(port))
        stdout, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 2
    assert stderr.strip().splitlines() == [
        f"graspd: port {port} is taken, perhaps by another graspd; use --port"
    ]
    assert "token" not in stdout.lower()


def test_serve_refuses_a_bad_time_scale(tmp_path) -> None:
    proc = _serve(tmp_path, "--time-scale", "-1")
    _, stderr = proc.communicate(timeout=30)
    assert proc.returncode == 2 and "--time-scale" in stderr


def test_config_names_the_port_viser_bound_when_the_asked_one_is_taken(tmp_path) -> None:
    port = _free_port()
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        viz_port = taken.getsockname()[1]
        proc = _serve(tmp_path, "--port", str(port), "--viz-port", str(viz_port))
        try:
            _until_up(proc, port)
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/v1/config", timeout=5) as r:
                bound = json.loads(r.read())["viz"]["port"]
            assert bound != viz_port
            # ... and the 3-D view is there, where the dashboard will look for it.
            with urllib.request.urlopen(f"http://127.0.0.1:{bound}/", timeout=5) as r:
                assert r.status == 200
        finally:
            proc.send_signal(signal.SIGTERM)
            proc.communicate(timeout=30)
