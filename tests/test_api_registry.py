"""The registry's validation, the error mapping and JSON, without a rig."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from server.api.endpoints_state import redact
from server.api.errors import ApiError, as_api_error, dumps
from server.api.jsonrpc import error_reply
from server.api.registry import Endpoint, Param, Registry, number
from server.daemon.control import GraspBusy
from server.daemon.jog import OperatorBusy
from server.devices.errors import DeviceTimeout, LimitError, NotReady


async def nothing(ctx, params):
    return params


MOVE = Endpoint(
    "thing.move", nothing, "POST", "thing/{side}/move",
    params=(
        Param("side", "string", choices=("left", "right"), in_path=True),
        number("x", lo=-10, hi=10),
        Param("n", "integer", minimum=1),
        Param("on", "boolean", default=False),
        Param("tags", "strings", choices=("a", "b")),
    ),
    any_of=("x", "n"),
)  # fmt: skip


def refused(code: str, raw, **kw) -> None:
    with pytest.raises(ApiError) as e:
        MOVE.validate(raw, **kw)
    assert (e.value.status, e.value.code) == (422, code), e.value.message


def test_validation() -> None:
    assert MOVE.validate({"side": "left", "x": 1}) == {"side": "left", "x": 1.0, "on": False}
    assert MOVE.validate({"x": 2}, path={"side": "right"})["side"] == "right"
    query = MOVE.validate({"x": "2.5", "n": "3", "on": "true", "tags": "a,b"}, text=True,
                          path={"side": "left"})  # fmt: skip
    assert query == {"side": "left", "x": 2.5, "n": 3, "on": True, "tags": ["a", "b"]}
    refused("missing_field", {"x": 1})  # the path parameter
    refused("missing_field", {"side": "left"})  # any_of
    refused("unknown_field", {"side": "left", "x": 1, "y": 2})
    refused("unknown_field", {"side": "left", "x": 1}, path={"side": "left"})
    refused("invalid_value", {"side": "up", "x": 1})
    refused("out_of_range", {"side": "left", "x": 11})
    refused("invalid_value", {"side": "left", "x": math.inf})
    refused("invalid_value", {"side": "left", "x": True})
    refused("invalid_value", {"side": "left", "n": 1.5})
    refused("out_of_range", {"side": "left", "n": 0})
    refused("invalid_value", {"side": "left", "x": 1, "on": 1})
    refused("invalid_value", {"side": "left", "x": 1, "tags": ["c"]})
    refused("invalid_value", {"side": "left", "x": 1, "tags": "a"})
    refused("invalid_value", {"x": "nope"}, text=True, path={"side": "left"})
    refused("invalid_value", {"x": "1", "on": "perhaps"}, text=True, path={"side": "left"})


def test_the_registry_refuses_duplicates_and_undeclared_path_parameters() -> None:
    reg = Registry([MOVE])
    with pytest.raises(ValueError):
        reg.add(MOVE)
    with pytest.raises(ValueError):
        reg.add(Endpoint("other", nothing, "POST", "thing/{side}/move", params=MOVE.params))
    with pytest.raises(ValueError):
        Endpoint("bad", nothing, "GET", "x/{id}")
    with pytest.raises(ValueError):
        Endpoint("half", nothing, "GET")
    assert reg.get("thing.move") is MOVE and reg.rest() == [MOVE]


@pytest.mark.parametrize(
    ("exc", "status", "code"),
    [
        (GraspBusy("g"), 409, "grasp_running"),
        (OperatorBusy("h"), 409, "busy"),
        (NotReady("n"), 503, "not_ready"),
        (LimitError("l"), 422, "out_of_range"),
        (DeviceTimeout("t"), 502, "device_error"),
        (KeyError("bug"), 500, "internal"),
    ],
)
def test_errors_map_to_statuses(exc, status, code) -> None:
    e = as_api_error(exc)
    assert (e.status, e.code) == (status, code)
    reply = error_reply(7, e)
    assert reply["id"] == 7 and reply["error"]["data"] == {"status": status, "code": code}


def test_json_has_no_nan_and_takes_numpy() -> None:
    text = dumps({"a": math.nan, "b": np.float64(1.5), "c": np.array([1, 2]), "d": [math.inf]})
    assert json.loads(text) == {"a": None, "b": 1.5, "c": [1, 2], "d": [None]}


def test_redaction() -> None:
    cfg = {"server": {"token": "s", "host": "h"}, "x": [{"api_key": "k"}], "secret": None}
    assert redact(cfg) == {
        "server": {"token": "<redacted>", "host": "h"},
        "x": [{"api_key": "<redacted>"}],
        "secret": None,
    }
