"""The operator's web dashboard: ``web/`` served as static files, no token needed.

``GET /`` is ``web/index.html``; everything else under ``web/`` is at ``/static/<path>``
(``/static/js/app.js``, ``/static/vendor/uplot/uPlot.iife.min.js``). The files are plain
HTML, CSS and JavaScript, with no build step. They carry no secret: the page asks for the
token and keeps it in the browser. Responses are ``no-cache`` (revalidated by
``Last-Modified``), so a browser picks up a new version of the dashboard at its next load.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from aiohttp import web

from server.api.errors import not_found

log = logging.getLogger("graspd.api.static")


def _web_dir() -> Path:
    # An installed wheel carries the dashboard as package data (server/web/, see setup.py);
    # a source tree or an editable install has it at the repository's root.
    packaged = Path(__file__).resolve().parents[1] / "web"
    return packaged if (packaged / "index.html").is_file() else packaged.parents[1] / "web"


WEB_DIR = _web_dir()
STATIC = "/static"
CONTENT_TYPES = {
    ".html": "text/html; charset=utf-8",
    ".css": "text/css; charset=utf-8",
    ".js": "text/javascript; charset=utf-8",
    ".json": "application/json",
    ".svg": "image/svg+xml",
    ".png": "image/png",
    ".ico": "image/x-icon",
    ".txt": "text/plain; charset=utf-8",
}
"""Only these are served: a stray file of another kind under ``web/`` stays private."""
HEADERS = {
    "Cache-Control": "no-cache",
    "X-Content-Type-Options": "nosniff",
    "Referrer-Policy": "no-referrer",
}
# The page talks to its own origin only (REST, websocket, MJPEG); the 3-D view is viser on
# another port of the same host, embedded in a frame.
CSP = (
    "default-src 'self'; img-src 'self' data: blob:; connect-src 'self' ws: wss:; "
    "frame-src http: https:; style-src 'self' 'unsafe-inline'; script-src 'self'; "
    "object-src 'none'; base-uri 'none'; form-action 'self'; frame-ancestors 'none'"
)


def dashboard(root: Path = WEB_DIR) -> Any:
    """The middleware that serves ``root`` at ``/`` and ``/static/`` to GET and HEAD.

    It answers only requests that no route matched, so the router, and the OpenAPI
    document that mirrors it, hold the API alone. Without ``root/index.html`` (an install
    without the dashboard) it passes everything on.
    """
    root = root.resolve()
    present = (root / "index.html").is_file()
    if not present:
        log.warning("event=no_dashboard dir=%s", root)

    @web.middleware
    async def serve(request: web.Request, handler: Any) -> web.StreamResponse:
        unrouted = request.match_info.http_exception is not None
        if not (present and unrouted and request.method in ("GET", "HEAD")):
            response: web.StreamResponse = await handler(request)
            return response
        path = request.path
        if path == "/":
            return _file(root / "index.html")
        if path.startswith(STATIC + "/"):
            return _file(_inside(root, path.removeprefix(STATIC + "/")))
        return await handler(request)

    return serve


def _inside(root: Path, rel: str) -> Path:
    """``root/rel`` if it is a servable file under ``root``; else a 404."""
    missing = not_found("not_found", f"no file {rel[:100]!r} in the dashboard")
    if "\x00" in rel:  # no file name holds one; the OS would refuse it (ValueError)
        raise missing
    try:
        target = (root / rel).resolve()
        servable = target.is_relative_to(root) and target.is_file()
    except (OSError, ValueError):  # a name too long, a loop of links ...
        raise missing from None
    hidden = any(part.startswith(".") for part in Path(rel).parts)
    if hidden or not servable or target.suffix not in CONTENT_TYPES:
        raise missing
    return target


def _file(path: Path) -> web.FileResponse:
    headers = {**HEADERS, "Content-Type": CONTENT_TYPES[path.suffix]}
    if path.suffix == ".html":
        headers["Content-Security-Policy"] = CSP
    return web.FileResponse(path, headers=headers)
