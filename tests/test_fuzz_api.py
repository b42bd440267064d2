"""Bad input at the API: the REST routes fuzzed from the OpenAPI document (schemathesis,
against the daemon's API on a port of 127.0.0.1) and the websocket fed malformed JSON,
unknown methods, wrong parameter types and oversized messages.

Nothing may answer 5xx, nothing may crash, and nothing may move: the fuzz runs without the
token (every mutating route refuses), and a second pass with the token fuzzes the read routes
only. The daemon's own bus is watched for any unit entering MOVING.
"""

from __future__ import annotations

import contextlib
import json
import time
from collections import Counter
from typing import Any

import aiohttp
import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.errors import Unsatisfiable
from reliability_support import MOVERS, BackgroundDaemon, record, rig_config, serve_api
from schemathesis import GenerationMode

from server.api.app import registry
from server.api.websocket import MAX_MESSAGE_BYTES
from server.devices.events import DeviceState, StateEvent

pytestmark = pytest.mark.slow  # `make test-fast` leaves this file out

TOKEN = "reliability-token"
EXAMPLES = 12
"""Per operation and generation mode (positive, negative): about 600 requests in all."""
SKIPPED = ("/stream", "/ws")
"""Never-ending responses (the MJPEG stream) and the websocket upgrade (fuzzed below)."""
METHODS = [e.method for e in registry()]


class Api:
    """The daemon (embedded rig, vergence off) with its API on a free port, and a record of
    every unit that entered MOVING."""

    def __init__(self) -> None:
        self.bg = BackgroundDaemon(rig_config(), vergence=False)
        self.runner, self.base = self.bg.run(serve_api(self.bg.sup, self.bg.ctl, TOKEN))
        self.moved: list[StateEvent] = []
        self._unsubscribe = self.bg.sup.bus.subscribe(self._on_event)

    def _on_event(self, event: StateEvent) -> None:
        if event.device in MOVERS and event.state == DeviceState.MOVING:
            self.moved.append(event)

    def assert_still(self) -> None:
        sup = self.bg.sup
        assert not self.moved, self.moved
        assert not sup.estopped
        assert not [d for d in sup.devices.values() if d.fault], sup.snapshot()["devices"]
        assert sup.snapshot()["ready"]

    def close(self) -> None:
        self._unsubscribe()
        self.bg.run(self.runner.cleanup())
        self.bg.close()


@pytest.fixture(scope="module")
def api() -> Any:
    a = Api()
    try:
        yield a
    finally:
        a.close()


def _fuzz_rest(api: Api, *, token: bool) -> tuple[Counter[int], int]:
    headers = {"Authorization": f"Bearer {TOKEN}"} if token else {}
    schema = schemathesis.openapi.from_url(api.base + "/api/v1/openapi.json")
    statuses: Counter[int] = Counter()
    operations = 0
    for result in schema.get_all_operations():
        op = result.ok()
        if op.path.endswith(SKIPPED) or (token and op.method.upper() != "GET"):
            continue
        operations += 1
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
            with contextlib.suppress(Unsatisfiable):  # nothing negative: a route with no params
                _fuzz_operation(api, op, mode, headers, statuses)()
    return statuses, operations


def _fuzz_operation(
    api: Api, op: Any, mode: GenerationMode, headers: dict[str, str], statuses: Counter[int]
) -> Any:
    @settings(max_examples=EXAMPLES, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))  # fmt: skip
    @given(case=op.as_strategy(mode))
    def call(case: Any) -> None:
        response = case.call(base_url=api.base, headers=headers, timeout=30)
        statuses[response.status_code] += 1
        assert response.status_code < 500, (op.label, case.as_curl_command())
        ctype = response.headers.get("content-type", [""])[0]
        assert ctype.startswith(("application/json", "image/jpeg")), (op.label, ctype)
        if not headers and op.method.upper() != "GET":
            # 429: the generated Authorization headers are wrong credentials, and after ten
            # of them the peer is refused outright (still a refusal).
            assert response.status_code in (401, 404, 429), (op.label, response.status_code)

    return call


@pytest.mark.parametrize("token", [False, True], ids=["no-token-all-routes", "token-read-routes"])
def test_rest_fuzz_from_the_openapi_document(api: Api, token: bool) -> None:
    t0 = time.monotonic()
    statuses, operations = _fuzz_rest(api, token=token)
    api.assert_still()
    record("fuzz_api", {
        "target": "REST " + ("with token, read routes" if token else "without token, all routes"),
        "operations": operations, "requests": sum(statuses.values()),
        "statuses": json.dumps(dict(sorted(statuses.items()))), "5xx": 0,
        "moved": len(api.moved), "seconds": round(time.monotonic() - t0, 1),
    })  # fmt: skip
    # Most read routes take no parameters: hypothesis has one request to make for those.
    assert sum(statuses.values()) > (10 if not token else 5) * operations


# -- the websocket -------------------------------------------------------------------------------

JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=20),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner,
                                                                max_size=4),
    max_leaves=12,
)  # fmt: skip
PARAM_NAMES = sorted({p.name for e in registry() for p in e.params})


def _request() -> st.SearchStrategy[dict[str, Any]]:
    params = st.one_of(
        JSON_VALUES,
        st.dictionaries(st.sampled_from(PARAM_NAMES), JSON_VALUES, max_size=4),
    )
    well_formed = st.fixed_dictionaries(  # a real method, wrong or odd parameters
        {"jsonrpc": st.just("2.0"), "id": st.integers(0, 10**6),
         "method": st.sampled_from(METHODS)},
        optional={"params": params},
    )  # fmt: skip
    return well_formed | st.fixed_dictionaries(
        {},
        optional={
            "jsonrpc": st.sampled_from(["2.0", "2.0", "1.0", 2.0, None]),
            "id": st.one_of(st.integers(), st.text(max_size=10), st.none(), st.floats(),
                            st.booleans(), st.lists(st.integers(), max_size=2)),
            "method": st.one_of(st.sampled_from(METHODS), st.text(max_size=20)),
            "params": params,
        },
    )  # fmt: skip


MESSAGES = st.one_of(
    st.text(max_size=200),
    JSON_VALUES.map(json.dumps),
    _request().map(json.dumps),
    st.lists(_request(), min_size=1, max_size=4).map(json.dumps),
    st.lists(st.sampled_from(["{", "}", "[", "]", '"', ":", ",", "null", "1e999", "NaN",
                              '"jsonrpc"', '"2.0"', '"method"', '"id"', '"params"']),
             max_size=30).map("".join),
)  # fmt: skip


class Socket:
    """A websocket client on the daemon's loop, without the token."""

    def __init__(self, api: Api) -> None:
        self.api = api
        self.session: aiohttp.ClientSession | None = None
        self.ws: aiohttp.ClientWebSocketResponse | None = None
        self.replies = 0
        self.errors: Counter[int] = Counter()
        self.sentinel = 0

    async def connect(self) -> None:
        if self.session is None:
            self.session = aiohttp.ClientSession()
        self.ws = await self.session.ws_connect(self.api.base + "/api/v1/ws")

    async def exchange(self, text: str) -> None:
        """Send ``text``, then a sentinel request; check every message up to its reply."""
        assert self.ws is not None
        await self.ws.send_str(text)
        self.sentinel += 1
        sid = f"sentinel-{self.sentinel}"
        await self.ws.send_json({"jsonrpc": "2.0", "id": sid, "method": "grasp.list"})
        deadline = time.monotonic() + 20
        while True:
            msg = await self.ws.receive(timeout=max(0.1, deadline - time.monotonic()))
            assert msg.type == aiohttp.WSMsgType.TEXT, (msg, text[:200])
            data = json.loads(msg.data)
            for reply in data if isinstance(data, list) else [data]:
                if reply.get("id") == sid:
                    assert "result" in reply, reply
                    return
                self._check(reply, text)

    def _check(self, reply: dict[str, Any], sent: str) -> None:
        if "method" in reply:
            return  # a notification (the fuzz may subscribe)
        self.replies += 1
        assert reply.get("jsonrpc") == "2.0", reply
        error = reply.get("error")
        if error is None:
            assert "result" in reply, reply
            return
        self.errors[error["code"]] += 1
        assert error["code"] != -32603, (error, sent[:300])  # internal error
        assert error["data"]["status"] < 500, (error, sent[:300])

    async def close(self) -> None:
        if self.ws is not None:
            await self.ws.close()
        if self.session is not None:
            await self.session.close()


def test_websocket_fuzz(api: Api) -> None:
    sock = Socket(api)
    api.bg.run(sock.connect())
    sent = Counter[str]()
    t0 = time.monotonic()

    @settings(max_examples=800, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))  # fmt: skip
    @given(MESSAGES)
    def exchange(text: str) -> None:
        sent["messages"] += 1
        api.bg.run(sock.exchange(text))

    try:
        exchange()

        # Oversized: the server closes that connection (1009), the daemon goes on.
        async def huge() -> int:
            assert sock.ws is not None
            big = "A" * MAX_MESSAGE_BYTES
            await sock.ws.send_str(
                '{"jsonrpc": "2.0", "id": 1, "method": "state.get", "params": {"x": "' + big + '"}}'
            )
            msg = await sock.ws.receive(timeout=10)
            while msg.type == aiohttp.WSMsgType.TEXT:
                # A reply to an earlier batch: each message is served by a task of its own
                # and a batch yields between its requests, so it may come after the
                # sentinel's.
                msg = await sock.ws.receive(timeout=10)
            assert msg.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED), msg
            code = sock.ws.close_code
            await sock.connect()
            # Just under the limit: parsed, refused as invalid params, the socket stays.
            await sock.exchange('{"jsonrpc": "2.0", "id": 2, "method": "state.get", "params": '
                                '{"x": "' + "B" * (MAX_MESSAGE_BYTES - 200) + '"}}')  # fmt: skip
            await sock.ws.send_bytes(b"\x00\xff binary")  # not JSON-RPC: an error reply
            await sock.exchange("{}")
            return int(code or 0)

        close_code = api.bg.run(huge())
        assert close_code == aiohttp.WSCloseCode.MESSAGE_TOO_BIG
    finally:
        api.bg.run(sock.close())
    api.assert_still()
    record("fuzz_api", {
        "target": "websocket JSON-RPC without token", "operations": len(METHODS),
        "requests": sent["messages"] + 3, "statuses": json.dumps(dict(sorted(sock.errors.items()))),
        "5xx": 0, "moved": len(api.moved), "seconds": round(time.monotonic() - t0, 1),
        "oversized_close_code": close_code,
    })  # fmt: skip
    assert sock.replies > 100
