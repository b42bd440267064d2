"""The OpenAPI document and the router hold each other: every route documented, every
documented operation served."""

from __future__ import annotations

import re
from typing import Any

import api_support
from api_support import REGISTRY

from server.api.openapi import document

# The shared fixtures, bound under names that no test argument shadows.
api_fixture = api_support.api_fixture
make_client_fixture = api_support.make_client_fixture
rig_fixture = api_support.rig_fixture

VERBS = {"get", "post", "put", "patch", "delete"}


def served(app: Any) -> set[tuple[str, str]]:
    routes = set()
    for route in app.router.routes():
        if route.method == "HEAD":
            continue  # aiohttp's own companion of GET
        routes.add((route.method.lower(), route.resource.canonical))
    return routes


def documented(doc: dict[str, Any]) -> set[tuple[str, str]]:
    return {(verb, path) for path, ops in doc["paths"].items() for verb in ops if verb in VERBS}


def concrete(path: str, op: dict[str, Any]) -> str:
    """The path with each parameter filled in with an allowed value."""
    schemas = {p["name"]: p["schema"] for p in op.get("parameters", []) if p["in"] == "path"}

    def fill(m: re.Match[str]) -> str:
        return str(schemas[m.group(1)].get("enum", ["some-id"])[0])

    return re.sub(r"{(\w+)}", fill, path)


async def test_every_route_is_documented_and_every_documented_route_served(api) -> None:
    resp = await api.get("/api/v1/openapi.json")
    assert resp.status == 200
    doc = await resp.json()
    assert doc == document(REGISTRY)  # served as generated
    assert served(api.app) == documented(doc)

    for path, ops in doc["paths"].items():
        for verb, op in ops.items():
            url = concrete(path, op)
            if url.endswith("/stream"):
                url = url.replace("/stream", "/snapshot")  # same route shape, ends by itself
            resp = await api.request(verb.upper(), url)
            # Not one of aiohttp's "no such route" or "wrong verb" answers.
            body = await resp.read()
            assert resp.status not in (404, 405) or b"not_found" not in body, (verb, url, body)
            assert resp.status != 405, (verb, url)
            code = str(resp.status)
            if resp.status != 400 or "ws" not in url:  # a GET with no upgrade is a 400
                assert code in op["responses"], (verb, url, resp.status)


def test_the_document_is_complete() -> None:
    doc = document(REGISTRY)
    assert doc["openapi"].startswith("3.")
    ids = [op["operationId"] for ops in doc["paths"].values() for op in ops.values()]
    assert len(ids) == len(set(ids))
    for e in REGISTRY.rest():
        assert e.verb is not None
        op = doc["paths"][f"/api/v1/{e.path}"][e.verb.lower()]
        assert op["operationId"] == op["x-jsonrpc-method"] == e.method
        assert op["summary"]
        assert str(e.status) in op["responses"]
        if e.mutates:
            assert op["security"] == [{"bearer": []}] and "401" in op["responses"]
        names = {p["name"] for p in op.get("parameters", [])}
        body = op.get("requestBody", {}).get("content", {}).get("application/json", {})
        names |= set(body.get("schema", {}).get("properties", {}))
        assert names == {p.name for p in e.params}, e.method
        for status, response in op["responses"].items():
            if int(status) >= 400:
                schema = response["content"]["application/json"]["schema"]
                assert schema == {"$ref": "#/components/schemas/Error"}
    # The websocket's description names every JSON-RPC method, websocket-only ones too.
    ws = doc["paths"]["/api/v1/ws"]["get"]["description"]
    for e in REGISTRY:
        assert e.method in ws
    assert "subscribe" in ws and "notify_state_update" in ws
