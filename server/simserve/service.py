"""``graspd sim``'s service: the simulated rig as a process of its own.

The four serial emulators run on pseudo-terminals (symlinks under the work folder), the two
cameras stream MJPEG over HTTP, and the control API lets an experiment (or a person) read
the simulator's truth and disturb the rig. All of it on one aiohttp server, loopback unless
``--allow-remote``:

- ``GET  /camera/{left|right}/stream``: ``multipart/x-mixed-replace`` MJPEG, up to 25 fps;
- ``GET  /camera/{left|right}/snapshot``: one JPEG rendered after the request arrived;
- ``/api/v1/sim/...``: the daemon's own simulator endpoints (``server.api.endpoints_sim``:
  ``truth``, ``object``, ``stand``, ``ptu/{side}/bump``, ``faults``), the same parameters,
  checks, errors and handlers, here over this process's rig;
- ``GET  /``: the ports.

Bad input answers the API's ``{"error": {"code", "message"}}`` and changes nothing. A body
must be ``application/json`` (415 otherwise): a page on another origin can send a
``text/plain`` POST without a CORS preflight, and it must not be able to set a fault.
"""

from __future__ import annotations

import functools
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

from aiohttp import web

from server.api import endpoints_sim
from server.api.auth import Auth
from server.api.context import API_STATE, ApiState
from server.api.errors import ApiError, json_response
from server.api.registry import Registry
from server.api.rest import BODY_VERBS, add_routes, errors_middleware
from server.api.settings import ApiSettings
from server.devices import names

if TYPE_CHECKING:
    from server.sim.mjpeg import FrameProducer
    from server.sim.rig import SimRig

DEFAULT_FPS = 25.0  # the cameras' frame rate (docs/rig.md)
SNAPSHOT_TIMEOUT_S = 2.0
SHUTDOWN_TIMEOUT_S = 1.0  # open streams are ended by closing the producers first
CAMERA_ROUTE = "/camera/{side:left|right}"


@dataclass
class SimState:
    """What the shared sim handlers and the REST layer read of ``ctx.api``: the rig, and no
    token (this process binds loopback unless told otherwise, as a bench instrument)."""

    simulation: SimRig
    settings: ApiSettings = field(default_factory=ApiSettings)
    auth: Auth = field(default_factory=lambda: Auth(None))

    def rig(self) -> SimRig:
        return self.simulation


@web.middleware
async def json_only(request: web.Request, handler: Any) -> web.StreamResponse:
    routed = request.match_info.http_exception is None  # else aiohttp's own 404 or 405
    if routed and request.method in BODY_VERBS and request.content_type != "application/json":
        raise ApiError(
            415,
            "unsupported_media_type",
            f"a {request.method} body must be application/json, not {request.content_type}",
        )
    response: web.StreamResponse = await handler(request)
    return response


class SimService:
    """SimRig + its HTTP server; ``start`` returns the ports dict (also in ``ports``)."""

    def __init__(
        self,
        *,
        seed: int = 0,
        time_scale: float = 1.0,
        workdir: str | Path | None = None,
        host: str = "127.0.0.1",
        port: int = 0,
        fps: float = DEFAULT_FPS,
        rig: SimRig | None = None,
        kind: str = "paper",
    ) -> None:
        # The rig (numpy, the renderer) is imported here: `graspd --help` should not pay.
        from server.sim.so101 import make_sim_rig

        self.rig = rig if rig is not None else make_sim_rig(kind, seed=seed, time_scale=time_scale)
        self.host = host
        self.port = port
        self.fps = fps
        self._workdir = Path(workdir) if workdir is not None else None
        self._own_workdir = False
        self.producers: dict[str, FrameProducer] = {}
        self._runner: web.AppRunner | None = None
        self._rig_started = False
        self.ports: dict[str, str] = {}
        self.control_url = ""

    @property
    def workdir(self) -> Path | None:
        return self._workdir

    async def start(self) -> dict[str, str]:
        try:
            return await self._start()
        except BaseException:
            await self.close()
            raise

    async def _start(self) -> dict[str, str]:
        from server.sim.mjpeg import FrameProducer

        if self._workdir is None:
            self._workdir = Path(tempfile.mkdtemp(prefix="graspd-sim-"))
            self._own_workdir = True
        serial_ports = await self.rig.start(self._workdir)
        self._rig_started = True
        for side in names.SIDES:
            source = functools.partial(self.rig.camera_frame, side)
            producer = FrameProducer(names.camera(side), source, fps=self.fps)
            producer.start()
            self.producers[side] = producer
        self._runner = web.AppRunner(
            self.make_app(),
            handle_signals=False,
            shutdown_timeout=SHUTDOWN_TIMEOUT_S,
            access_log_format='remote=%a request="%r" status=%s bytes=%b duration_s=%Tf',
        )
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.host, self.port)
        await site.start()
        bound = self._runner.addresses[0][1]
        self.control_url = f"http://{url_host(self.host)}:{bound}"
        self.ports = dict(serial_ports)  # the paper's four devices, or the SO-101's bus
        for side in names.SIDES:
            self.ports[names.camera(side)] = f"{self.control_url}/camera/{side}/stream"
        self.ports["control"] = self.control_url
        return dict(self.ports)

    async def close(self) -> None:
        # Producers first: that ends every open stream, so the server stops at once.
        producers, self.producers = self.producers, {}
        for producer in producers.values():
            await producer.close()
        if self._runner is not None:
            runner, self._runner = self._runner, None
            await runner.cleanup()
        if self._rig_started:
            self._rig_started = False
            await self.rig.close()
        if self._own_workdir and self._workdir is not None:
            shutil.rmtree(self._workdir, ignore_errors=True)
            self._own_workdir = False

    # -- the app -----------------------------------------------------------------------------

    def make_app(self) -> web.Application:
        app = web.Application(middlewares=[errors_middleware, json_only], client_max_size=64 << 10)
        # The sim handlers read only ``rig()`` (and the REST layer ``auth`` and ``settings``)
        # of the daemon's ApiState: SimState offers exactly those.
        app[API_STATE] = cast(ApiState, SimState(self.rig))
        add_routes(app, Registry(endpoints_sim.ENDPOINTS))
        app.router.add_get("/", self._index)
        app.router.add_get(f"{CAMERA_ROUTE}/stream", self._stream)
        app.router.add_get(f"{CAMERA_ROUTE}/snapshot", self._snapshot)
        return app

    async def _index(self, request: web.Request) -> web.Response:
        return json_response({"ports": self.ports})

    async def _stream(self, request: web.Request) -> web.StreamResponse:
        from server.sim.mjpeg import stream_handler

        return await stream_handler(request, self.producers[request.match_info["side"]])

    async def _snapshot(self, request: web.Request) -> web.Response:
        from server.sim.mjpeg import snapshot

        side = request.match_info["side"]
        frame = await snapshot(self.producers[side], SNAPSHOT_TIMEOUT_S)
        if frame is None:
            raise ApiError(
                503, "no_frame", f"camera {side} gave no frame in {SNAPSHOT_TIMEOUT_S:g} s"
            )
        return web.Response(
            body=frame.jpeg, content_type="image/jpeg", headers={"Cache-Control": "no-store"}
        )


def url_host(host: str) -> str:
    """The host to put in URLs: a wildcard bind is reached on loopback."""
    if host in ("", "0.0.0.0"):
        return "127.0.0.1"
    if host == "::":
        return "[::1]"
    return f"[{host}]" if ":" in host else host
