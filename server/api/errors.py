"""The API's one error shape, ``{"error": {"code", "message"}}``, and JSON that never fails.

Handlers raise; both transports turn what they raise into the same status and code through
``as_api_error``, so a refusal reads the same over REST and JSON-RPC.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import logging
import math
from functools import partial
from typing import Any

import numpy as np
from aiohttp import web

from server.daemon.control import DemoBusy, GraspBusy, NothingHeld, ObjectHeld, PlaceBusy
from server.daemon.jog import OperatorBusy
from server.daemon.supervisor import HomingUnderWay
from server.devices.errors import DeviceError, LimitError, NotReady
from server.devices.ownership import DeviceBusy

log = logging.getLogger("graspd.api")


class ApiError(Exception):
    def __init__(self, status: int, code: str, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.code = code
        self.message = message

    def body(self) -> dict[str, Any]:
        return {"error": {"code": self.code, "message": self.message}}


def bad_request(code: str, message: str) -> ApiError:
    return ApiError(400, code, message)


def unauthorized(message: str = "a valid bearer token is required") -> ApiError:
    return ApiError(401, "unauthorized", message)


def forbidden(code: str, message: str) -> ApiError:
    return ApiError(403, code, message)


def not_found(code: str, message: str) -> ApiError:
    return ApiError(404, code, message)


def invalid(code: str, message: str) -> ApiError:
    return ApiError(422, code, message)


# aiohttp's own refusals (no route, wrong verb, body too large, a malformed request) in the
# API's shape.
HTTP_CODES = {
    400: "bad_request",
    401: "unauthorized",
    403: "forbidden",
    404: "not_found",
    405: "method_not_allowed",
    408: "timeout",
    413: "too_large",
    414: "too_large",
    417: "expectation_failed",
    421: "misdirected",
    429: "too_many_requests",
    431: "too_large",
    501: "not_implemented",
    503: "unavailable",
    505: "http_version",
}


def as_api_error(exc: BaseException) -> ApiError:
    """The status and code for whatever a handler raised (unexpected: 500, and logged)."""
    if isinstance(exc, ApiError):
        return exc
    if isinstance(exc, DemoBusy):
        return ApiError(409, "demo_running", str(exc))
    if isinstance(exc, PlaceBusy):
        return ApiError(409, "place_running", str(exc))
    if isinstance(exc, GraspBusy):
        return ApiError(409, "grasp_running", str(exc))
    if isinstance(exc, ObjectHeld):
        return ApiError(409, "object_held", str(exc))
    if isinstance(exc, NothingHeld):
        return ApiError(409, "nothing_held", str(exc))
    if isinstance(exc, (OperatorBusy, DeviceBusy, HomingUnderWay)):
        return ApiError(409, "busy", str(exc))
    if isinstance(exc, NotReady):
        return ApiError(503, "not_ready", str(exc))
    if isinstance(exc, LimitError):
        return ApiError(422, "out_of_range", str(exc))
    if isinstance(exc, DeviceError):
        # The device answered wrongly or not at all; it has latched a fault by now.
        return ApiError(502, "device_error", str(exc))
    if isinstance(exc, web.HTTPException):
        return ApiError(exc.status, HTTP_CODES.get(exc.status, "http_error"), exc.reason)
    if isinstance(exc, RecursionError):
        # What json.loads raises for nesting deeper than the interpreter's stack: the
        # client's doing, not a fault of ours.
        return bad_request("too_deep", "the JSON is nested too deeply")
    log.error("event=handler_failed error=%r", exc, exc_info=exc)
    return ApiError(500, "internal", f"internal error: {type(exc).__name__}")


# -- JSON ----------------------------------------------------------------------------------


def _plain(value: Any) -> Any:
    """JSON for what snapshots hold besides plain types: numpy values, dataclasses, enums."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return dataclasses.asdict(value)
    if isinstance(value, enum.Enum):
        return value.value
    if isinstance(value, (set, frozenset)):
        return sorted(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def finite(value: Any) -> Any:
    """NaN and inf are not JSON: an unknown value is null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    if isinstance(value, np.ndarray):
        return finite(value.tolist())
    if isinstance(value, np.generic):
        return finite(value.item())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return finite(dataclasses.asdict(value))
    return value


_dumps = partial(json.dumps, default=_plain, allow_nan=False, separators=(",", ":"))


def dumps(data: Any) -> str:
    return _dumps(finite(data))


def json_response(data: Any, status: int = 200) -> web.Response:
    return web.json_response(finite(data), status=status, dumps=_dumps)


def error_response(error: ApiError) -> web.Response:
    return json_response(error.body(), error.status)
