"""The OpenAPI 3.1 document, generated from the registry (and the few routes beside it)."""

from __future__ import annotations

from typing import Any

from server.api.messages import (
    GRASP_MESSAGES,
    DeviceStateChange,
    Fault,
    Message,
    Snapshot,
    StateUpdate,
)
from server.api.registry import MAX_ITEMS, Endpoint, Param, Registry
from server.api.rest import API, BODY_VERBS

VERSION = "1.0.0"

ERROR_TEXT = {
    400: "Malformed request: the body is not JSON, or not an object.",
    401: "A token is needed and was not given, or a wrong token or ticket was given.",
    404: "No such thing (or, for sim/*, the rig is not simulated: not_simulated).",
    409: "Busy: a grasp (grasp_running) or homing (busy) is under way.",
    422: "A parameter is unknown, missing, of the wrong type or out of range; or the device "
    "refused the target before sending it (out_of_range).",
    502: "The device failed to carry the command out (device_error); it has latched a fault.",
    503: "The devices are not ready: not homed, faulted, or the e-stop is latched.",
}

COMPONENTS: dict[str, Any] = {
    "schemas": {
        "Error": {
            "type": "object",
            "required": ["error"],
            "properties": {
                "error": {
                    "type": "object",
                    "required": ["code", "message"],
                    "properties": {
                        "code": {"type": "string", "examples": ["grasp_running"]},
                        "message": {"type": "string"},
                    },
                }
            },
        },
        "CommandResult": {
            "type": "object",
            "description": "What a motion command did after the safety checks.",
            "properties": {
                "requested": {"type": "object", "additionalProperties": {"type": "number"}},
                "sent": {
                    "type": "object",
                    "description": "The target as sent, after clipping to the limits.",
                    "additionalProperties": {"type": "number"},
                },
                "clipped": {"type": "array", "items": {"type": "string"}},
            },
        },
    },
    "securitySchemes": {
        "bearer": {"type": "http", "scheme": "bearer"},
        "ticket": {
            "type": "apiKey",
            "in": "query",
            "name": "token",
            "description": "A one-shot ticket from POST auth/ticket (websocket and cameras).",
        },
    },
}


def schema(p: Param) -> dict[str, Any]:
    kinds = {"number": "number", "integer": "integer", "boolean": "boolean", "string": "string"}
    if p.kind == "strings":
        items: dict[str, Any] = {"type": "string"}
        if p.choices:
            items["enum"] = list(p.choices)
        elif p.max_length is not None:
            items["maxLength"] = p.max_length
        out: dict[str, Any] = {"type": "array", "items": items, "maxItems": MAX_ITEMS}
    else:
        out = {"type": kinds[p.kind]}
        if p.choices:
            out["enum"] = list(p.choices)
        elif p.kind == "string" and p.max_length is not None:
            out["maxLength"] = p.max_length
    if p.minimum is not None:
        out["minimum"] = p.minimum
    if p.maximum is not None:
        out["maximum"] = p.maximum
    if p.doc:
        out["description"] = p.doc
    if p.default is not None:
        out["default"] = p.default
    return out


def _error(status: int) -> dict[str, Any]:
    return {
        "description": ERROR_TEXT.get(status, "Error."),
        "content": {"application/json": {"schema": {"$ref": "#/components/schemas/Error"}}},
    }


def operation(e: Endpoint) -> dict[str, Any]:
    assert e.verb is not None
    parameters = [
        {"name": p.name, "in": "path", "required": True, "schema": schema(p)}
        for p in e.params
        if p.in_path
    ]
    op: dict[str, Any] = {
        "operationId": e.method,
        "summary": e.summary,
        "x-jsonrpc-method": e.method,
        "tags": [e.method.split(".")[0]],
    }
    statuses = {401, *e.errors}
    body = [p for p in e.params if not p.in_path]
    if e.verb in BODY_VERBS:
        statuses |= {400, 422}
        if body:
            required = [p.name for p in body if p.required]
            obj: dict[str, Any] = {
                "type": "object",
                "properties": {p.name: schema(p) for p in body},
                "additionalProperties": False,
            }
            if required:
                obj["required"] = required
            if e.any_of:
                obj["minProperties"] = 1
            op["requestBody"] = {
                "required": bool(required or e.any_of),
                "content": {"application/json": {"schema": obj}},
            }
    else:
        if body:
            statuses.add(422)
        parameters += [
            {"name": p.name, "in": "query", "required": p.required, "schema": schema(p)}
            for p in body
        ]
    if any(p.in_path for p in e.params) or e.simulated:
        statuses.add(404)
    if parameters:
        op["parameters"] = parameters
    result = dict(e.result) if e.result is not None else {"type": "object"}
    op["responses"] = {
        str(e.status): {
            "description": "Accepted: it goes on." if e.status == 202 else "OK.",
            "content": {"application/json": {"schema": result}},
        },
        **{str(s): _error(s) for s in sorted(statuses)},
    }
    # Reads are open unless the daemon protects them; the token then works as well.
    op["security"] = [{"bearer": []}] if e.mutates else [{}, {"bearer": []}]
    return op


def _websocket(registry: Registry) -> dict[str, Any]:
    methods = ", ".join(sorted(e.method for e in registry))
    messages: list[type[Message]] = [Snapshot, StateUpdate, DeviceStateChange, Fault]
    messages += GRASP_MESSAGES.values()
    notes = ", ".join(m.METHOD for m in messages)
    return {
        "get": {
            "operationId": "websocket",
            "summary": "JSON-RPC 2.0 and telemetry over a websocket.",
            "description": (
                "Every endpoint is a JSON-RPC method here, by its operationId: "
                f"{methods}. Call 'subscribe' with topics (state, grasp, events) for a "
                "snapshot then changes; notifications: "
                f"{notes}. Connect with Authorization: Bearer or ?token=<ticket> to call "
                "mutating methods. Closes 1001 on daemon shutdown, 1008 for a client too "
                "slow to read."
            ),
            "tags": ["websocket"],
            "security": [{}, {"bearer": []}, {"ticket": []}],
            "responses": {"101": {"description": "Switching protocols."}, "401": _error(401)},
        }
    }


def _camera(kind: str) -> dict[str, Any]:
    stream = kind == "stream"
    media = "multipart/x-mixed-replace" if stream else "image/jpeg"
    return {
        "get": {
            "operationId": f"camera.{kind}",
            "summary": "MJPEG stream of a camera." if stream else "One JPEG of a camera.",
            "tags": ["cameras"],
            "parameters": [
                {
                    "name": "side",
                    "in": "path",
                    "required": True,
                    "schema": {"type": "string", "enum": ["left", "right"]},
                },
                {
                    "name": "overlay",
                    "in": "query",
                    "required": False,
                    "schema": {"type": "boolean", "default": False},
                    "description": "Draw blobs, the gripper's stripes, the object, the centre.",
                },
            ],
            "security": [{}, {"bearer": []}, {"ticket": []}],
            "responses": {
                "200": {"description": "Frames.", "content": {media: {}}},
                **{str(s): _error(s) for s in (401, 404, 422, 503)},
            },
        }
    }


EXTRA_PATHS = {
    f"{API}/ws": "websocket",
    f"{API}/cameras/{{side}}/stream": "stream",
    f"{API}/cameras/{{side}}/snapshot": "snapshot",
    f"{API}/openapi.json": "openapi",
}
"""The routes served beside the registry's (the app adds exactly these)."""


def document(registry: Registry) -> dict[str, Any]:
    paths: dict[str, dict[str, Any]] = {}
    for e in registry.rest():
        assert e.verb is not None
        paths.setdefault(f"{API}/{e.path}", {})[e.verb.lower()] = operation(e)
    for path, kind in EXTRA_PATHS.items():
        if kind == "websocket":
            paths[path] = _websocket(registry)
        elif kind == "openapi":
            paths[path] = {
                "get": {
                    "operationId": "openapi",
                    "summary": "This document.",
                    "tags": ["meta"],
                    "security": [{}],
                    "responses": {"200": {"description": "OpenAPI 3.1."}},
                }
            }
        else:
            paths[path] = _camera(kind)
    return {
        "openapi": "3.1.0",
        "info": {
            "title": "graspd",
            "version": VERSION,
            "description": "The reach-and-grasp daemon's API. Every error is "
            '{"error": {"code", "message"}}. Units: millimetres and degrees.',
        },
        "servers": [{"url": "/"}],
        "paths": paths,
        "components": COMPONENTS,
    }
