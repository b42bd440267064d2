"""The dashboard's files over HTTP: served without a token, only from web/, beside the API."""

from __future__ import annotations

from pathlib import Path

from aiohttp import web

from server.api.app import make_app
from server.api.static import CONTENT_TYPES, WEB_DIR, dashboard
from server.daemon.config import DaemonConfig
from server.daemon.supervisor import Supervisor

TOKEN = "s3cret"


def app(**settings: object) -> web.Application:
    from server.api.settings import ApiSettings

    return make_app(Supervisor(DaemonConfig()), settings=ApiSettings(token=TOKEN, **settings))


async def test_the_page_and_its_files_need_no_token(aiohttp_client) -> None:
    client = await aiohttp_client(app(protect_reads=True))
    resp = await client.get("/")
    assert resp.status == 200
    assert resp.headers["Content-Type"] == "text/html; charset=utf-8"
    assert "default-src 'self'" in resp.headers["Content-Security-Policy"]
    assert resp.headers["Cache-Control"] == "no-cache"
    page = await resp.text()
    assert "E-STOP" in page
    # Every file the page names is there.
    for ref in ("/static/css/app.css", "/static/js/app.js", "/static/js/api.js",
                "/static/js/plots.js", "/static/vendor/uplot/uPlot.iife.min.js",
                "/static/vendor/uplot/uPlot.min.css", "/static/img/favicon.svg"):  # fmt: skip
        r = await client.get(ref)
        assert r.status == 200, ref
        assert r.headers["Content-Type"] == CONTENT_TYPES[Path(ref).suffix], ref
        # Only the framing part of the policy: the page's own is for HTML.
        assert r.headers["Content-Security-Policy"] == "frame-ancestors 'none'", ref
    # The API behind it still wants the token (protect_reads here).
    assert (await client.get("/api/v1/state")).status == 401


async def test_nothing_outside_web_is_served(aiohttp_client) -> None:
    client = await aiohttp_client(app())
    for path in ("/static/../pyproject.toml", "/static/%2e%2e/pyproject.toml",
                 "/static/..%2fserver/cli.py", "/static/vendor/README.md",
                 "/static/vendor/uplot/LICENSE", "/static/.hidden", "/static/js",
                 "/static/", "/index.html", "/static/nope.js"):  # fmt: skip
        resp = await client.get(path)
        assert resp.status == 404, path
        body = await resp.json()
        assert body["error"]["code"] == "not_found", path
    # Only GET and HEAD; the API's own routes and errors are untouched.
    assert (await client.head("/")).status == 200
    assert (await client.post("/")).status in (404, 405)
    assert (await client.get("/api/v1/nope")).status == 404
    assert (await client.get("/api/v1/state")).status == 200


async def test_without_the_files_the_api_stands_alone(aiohttp_client, tmp_path) -> None:
    async def api(request: web.Request) -> web.Response:
        return web.json_response({"ok": True})

    inner = web.Application(middlewares=[dashboard(tmp_path)])
    inner.router.add_get("/api", api)
    client = await aiohttp_client(inner)
    assert (await client.get("/")).status == 404
    assert (await client.get("/api")).status == 200


def test_the_dashboard_is_where_the_middleware_looks() -> None:
    assert (WEB_DIR / "index.html").is_file()
    assert (WEB_DIR / "vendor" / "uplot" / "LICENSE").is_file()
