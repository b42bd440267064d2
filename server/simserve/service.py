"""``graspd sim``: the simulated rig as a process of its own.

The four serial emulators run on pseudo-terminals (symlinks under the work folder), the two
cameras stream MJPEG over HTTP, and a small JSON API lets an experiment (or a person) read
the simulator's truth and disturb the rig. All of it on one aiohttp server, loopback by
default:

- ``GET  /camera/{left|right}/stream``: ``multipart/x-mixed-replace`` MJPEG, up to 25 fps;
- ``GET  /camera/{left|right}/snapshot``: one JPEG rendered after the request arrived;
- ``GET  /truth``: true poses of the gripper, object, cameras and stand;
- ``POST /object``: ``{"x", "y", "z"}`` mm (the object's base centre), optional ``"shape"``;
- ``POST /stand``: ``x_mm``, ``y_mm``, ``yaw_deg``, ``base_height_mm`` move the whole stand
  on the table; ``left_mm``, ``right_mm``, ``height_mm`` push the carriages to those positions
  by hand, behind the controller's back (its step counters do not change);
- ``POST /ptu/{left|right}/bump``: ``{"pan_deg", "tilt_deg"}``, a knock on the head;
- ``GET|POST|DELETE /faults``: the fault switches (see ``server.sim.faults``).

Bad input answers ``{"error": {"code", "message"}}`` with 400 (not a JSON object), 404 (no
such route or side) or 422 (a field missing, unknown or out of range) and changes nothing.

The ports file (``--ports-json``) is what ``[rig] ports_file`` in the daemon's config reads:
keys ``ptu_left ptu_right stand arm`` (pty paths), ``camera_left camera_right`` (stream URLs)
and ``control`` (base URL). It is written atomically once everything listens, printed to
stdout as one JSON line, and removed at exit, so that its presence means "sim running".
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import functools
import json
import logging
import math
import os
import shutil
import signal
import sys
import tempfile
from collections.abc import Awaitable, Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from server.sim.faults import CAMERA_MODES, SERIAL_MODES

# aiohttp, numpy, OpenCV and the rig are imported where they are used: `graspd --help`
# registers this subcommand and should not pay for them (as server/cli.py does).
if TYPE_CHECKING:
    from aiohttp import web

    from server.sim.mjpeg import FrameProducer
    from server.sim.rig import SimRig

log = logging.getLogger("graspd.sim")

# The ports file's names (the daemon's config reads them); SimRig's own, checked at start.
CAMERAS = ("left", "right")
SERIAL_DEVICES = ("ptu_left", "ptu_right", "stand", "arm")
CAMERA_DEVICES = tuple(f"camera_{side}" for side in CAMERAS)

DEFAULT_FPS = 25.0  # the cameras' frame rate (RIG.md)
SNAPSHOT_TIMEOUT_S = 2.0
SHUTDOWN_TIMEOUT_S = 1.0  # open streams are ended by closing the producers first

# Bounds on disturbances: wide enough for any experiment on a table, narrow enough to catch
# a unit mix-up (metres for millimetres, radians for degrees is not caught, but 1e3 is).
OBJECT_XY_MM = 2000.0
OBJECT_Z_MM = (0.0, 1500.0)
STAND_XY_MM = 3000.0
STAND_YAW_DEG = 45.0
STAND_BASE_HEIGHT_MM = (0.0, 3000.0)
BUMP_DEG = 45.0
MAX_DELAY_S = 600.0

Handler = Callable[["web.Request"], Awaitable["web.StreamResponse"]]


# -- errors and input ----------------------------------------------------------------------------


class ApiError(Exception):
    def __init__(self, status: int, code: str, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.code = code
        self.message = message


def _dumps(data: Any) -> str:
    def default(o: Any) -> Any:
        # numpy scalars and arrays that slip into truth
        if hasattr(o, "tolist"):
            return o.tolist()
        raise TypeError(f"{type(o).__name__} is not JSON serialisable")

    return json.dumps(data, default=default)


def _json(data: Any, status: int = 200) -> web.Response:
    from aiohttp import web

    return web.json_response(data, status=status, dumps=_dumps)


def error_response(status: int, code: str, message: str) -> web.Response:
    return _json({"error": {"code": code, "message": message}}, status)


_HTTP_CODES = {404: "not_found", 405: "method_not_allowed", 413: "too_large"}


async def _errors(request: web.Request, handler: Handler) -> web.StreamResponse:
    from aiohttp import web

    try:
        return await handler(request)
    except ApiError as e:
        return error_response(e.status, e.code, e.message)
    except web.HTTPException as e:
        # aiohttp's own 404/405 become the API's JSON shape too
        if e.status < 400:
            raise
        return error_response(e.status, _HTTP_CODES.get(e.status, "http_error"), e.reason)


async def _body(request: web.Request) -> dict[str, Any]:
    try:
        data = await request.json()
    except ValueError as e:
        raise ApiError(400, "bad_json", f"body is not valid JSON: {e}") from None
    if not isinstance(data, dict):
        raise ApiError(400, "not_object", "body must be a JSON object")
    return data


def _only(data: Mapping[str, Any], allowed: Sequence[str]) -> None:
    unknown = sorted(set(data) - set(allowed))
    if unknown:
        raise ApiError(
            422,
            "unknown_field",
            f"unknown field(s) {', '.join(unknown)}; expected {', '.join(allowed)}",
        )


def _number(
    data: Mapping[str, Any], key: str, lo: float, hi: float, *, required: bool = False
) -> float | None:
    if key not in data or (data[key] is None and not required):
        if required:
            raise ApiError(422, "missing_field", f"field {key!r} is required")
        return None
    v = data[key]
    # bool is an int in Python, but true is no coordinate
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ApiError(422, "invalid_value", f"{key!r} must be a finite number")
    if not lo <= v <= hi:
        raise ApiError(422, "out_of_range", f"{key!r} must be within [{lo:g}, {hi:g}], got {v}")
    return float(v)


def _side(request: web.Request) -> str:
    side = request.match_info["side"]
    if side not in CAMERAS:
        raise ApiError(404, "not_found", f"no side {side!r}; expected left or right")
    return side


# -- the service ---------------------------------------------------------------------------------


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
    ) -> None:
        from server.sim import rig as rig_module

        assert (rig_module.CAMERAS, rig_module.SERIAL_DEVICES) == (CAMERAS, SERIAL_DEVICES)
        self.rig = rig if rig is not None else rig_module.SimRig(seed, time_scale)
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
        from aiohttp import web

        from server.sim.mjpeg import FrameProducer

        if self._workdir is None:
            self._workdir = Path(tempfile.mkdtemp(prefix="graspd-sim-"))
            self._own_workdir = True
        serial_ports = await self.rig.start(self._workdir)
        self._rig_started = True
        for side in CAMERAS:
            source = functools.partial(self.rig.camera_frame, side)
            producer = FrameProducer(f"camera_{side}", source, fps=self.fps)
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
        self.control_url = f"http://{_url_host(self.host)}:{bound}"
        self.ports = {name: serial_ports[name] for name in SERIAL_DEVICES}
        for side in CAMERAS:
            self.ports[f"camera_{side}"] = f"{self.control_url}/camera/{side}/stream"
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
        from aiohttp import web

        app = web.Application(middlewares=[web.middleware(_errors)], client_max_size=64 * 1024)
        app.add_routes(
            [
                web.get("/", self._index),
                web.get("/camera/{side}/stream", self._stream),
                web.get("/camera/{side}/snapshot", self._snapshot),
                web.get("/truth", self._truth),
                web.post("/object", self._object),
                web.post("/stand", self._stand),
                web.post("/ptu/{side}/bump", self._bump),
                web.get("/faults", self._faults_get),
                web.post("/faults", self._faults_post),
                web.delete("/faults", self._faults_delete),
            ]
        )
        return app

    async def _index(self, request: web.Request) -> web.Response:
        return _json({"ports": self.ports})

    async def _stream(self, request: web.Request) -> web.StreamResponse:
        from server.sim.mjpeg import stream_handler

        side = _side(request)
        return await stream_handler(request, self.producers[side])

    async def _snapshot(self, request: web.Request) -> web.Response:
        from aiohttp import web

        from server.sim.mjpeg import snapshot

        side = _side(request)
        frame = await snapshot(self.producers[side], SNAPSHOT_TIMEOUT_S)
        if frame is None:
            raise ApiError(
                503, "no_frame", f"camera {side} gave no frame in {SNAPSHOT_TIMEOUT_S:g} s"
            )
        return web.Response(
            body=frame.jpeg, content_type="image/jpeg", headers={"Cache-Control": "no-store"}
        )

    async def _truth(self, request: web.Request) -> web.Response:
        return _json(self.rig.truth())

    async def _object(self, request: web.Request) -> web.Response:
        data = await _body(request)
        _only(data, ("x", "y", "z", "shape"))
        x = _number(data, "x", -OBJECT_XY_MM, OBJECT_XY_MM, required=True)
        y = _number(data, "y", -OBJECT_XY_MM, OBJECT_XY_MM, required=True)
        z = _number(data, "z", *OBJECT_Z_MM, required=True)
        shape = data.get("shape", "cylinder")
        if shape not in ("cylinder", "box"):
            raise ApiError(422, "invalid_value", "'shape' must be 'cylinder' or 'box'")
        assert x is not None and y is not None and z is not None
        self.rig.place_object(x, y, z, shape)
        return _json({"object": self.rig.truth()["object"]})

    async def _stand(self, request: web.Request) -> web.Response:
        from server.sim.emulators.isel import TRAVEL_MM

        data = await _body(request)
        pose_keys = ("x_mm", "y_mm", "yaw_deg", "base_height_mm")
        axis_keys = ("left_mm", "right_mm", "height_mm")
        _only(data, pose_keys + axis_keys)
        # Everything is checked before anything moves.
        pose = {
            "x_mm": _number(data, "x_mm", -STAND_XY_MM, STAND_XY_MM),
            "y_mm": _number(data, "y_mm", -STAND_XY_MM, STAND_XY_MM),
            "yaw_deg": _number(data, "yaw_deg", -STAND_YAW_DEG, STAND_YAW_DEG),
            "base_height_mm": _number(data, "base_height_mm", *STAND_BASE_HEIGHT_MM),
        }
        axes = [_number(data, k, 0.0, TRAVEL_MM[i]) for i, k in enumerate(axis_keys)]
        if all(v is None for v in pose.values()) and all(v is None for v in axes):
            raise ApiError(422, "missing_field", f"give one of {', '.join(pose_keys + axis_keys)}")
        if any(v is not None for v in pose.values()):
            self.rig.move_stand(**pose)
        for i, mm in enumerate(axes):
            if mm is not None:
                self.rig.stand.displace_to(i, mm)
        return _json({"stand": self.rig.truth()["stand"]})

    async def _bump(self, request: web.Request) -> web.Response:
        side = _side(request)
        data = await _body(request)
        _only(data, ("pan_deg", "tilt_deg"))
        pan = _number(data, "pan_deg", -BUMP_DEG, BUMP_DEG)
        tilt = _number(data, "tilt_deg", -BUMP_DEG, BUMP_DEG)
        if pan is None and tilt is None:
            raise ApiError(422, "missing_field", "give 'pan_deg' and/or 'tilt_deg'")
        self.rig.bump_ptu(side, pan or 0.0, tilt or 0.0)
        pan_rad, tilt_rad = self.rig.truth()["ptu"][side]
        return _json(
            {
                "ptu": {
                    "side": side,
                    "pan_deg": math.degrees(pan_rad),
                    "tilt_deg": math.degrees(tilt_rad),
                }
            }
        )

    def _fault_states(self) -> dict[str, Any]:
        switches = {name: emu.faults for name, emu in self.rig.emulators.items()}
        switches |= {f"camera_{side}": sw for side, sw in self.rig.camera_faults.items()}
        out: dict[str, Any] = {}
        for name, sw in switches.items():
            f = sw.active
            out[name] = (
                None if f is None else {"mode": f.mode, "count": f.count, "delay_s": f.delay_s}
            )
        return {"faults": out}

    async def _faults_get(self, request: web.Request) -> web.Response:
        return _json(self._fault_states())

    async def _faults_post(self, request: web.Request) -> web.Response:
        data = await _body(request)
        _only(data, ("device", "mode", "count", "delay_s"))
        device, mode = data.get("device"), data.get("mode")
        devices = SERIAL_DEVICES + CAMERA_DEVICES
        if not isinstance(device, str) or device not in devices:
            raise ApiError(422, "invalid_value", f"'device' must be one of {', '.join(devices)}")
        modes = CAMERA_MODES if device in CAMERA_DEVICES else SERIAL_MODES
        if not isinstance(mode, str) or mode not in modes:
            kind = "camera" if device in CAMERA_DEVICES else "serial"
            raise ApiError(
                422,
                "invalid_value",
                f"'mode' for {kind} device {device} must be one of {', '.join(modes)}",
            )
        count = data.get("count")
        if count is not None and (
            isinstance(count, bool) or not isinstance(count, int) or count < 1
        ):
            raise ApiError(422, "invalid_value", "'count' must be an integer >= 1 (or null)")
        delay = _number(data, "delay_s", 0.0, MAX_DELAY_S)
        self.rig.set_fault(device, mode, count, 1.0 if delay is None else delay)
        return _json(self._fault_states())

    async def _faults_delete(self, request: web.Request) -> web.Response:
        self.rig.clear_faults()
        return _json(self._fault_states())


def _url_host(host: str) -> str:
    """The host to put in URLs: a wildcard bind is reached on loopback."""
    if host in ("", "0.0.0.0"):
        return "127.0.0.1"
    if host == "::":
        return "[::1]"
    return f"[{host}]" if ":" in host else host


# -- the ports file ------------------------------------------------------------------------------


def write_ports_file(path: Path, ports: Mapping[str, str]) -> None:
    """Write atomically: a reader never sees half a file (temp file + rename, same folder)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(dict(ports), f, indent=2)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _remove_ports_file(path: Path, ports: Mapping[str, str]) -> None:
    # Only if it is still ours: a newer sim may have written its own meanwhile.
    try:
        if json.loads(path.read_text()) == dict(ports):
            path.unlink()
    except (OSError, ValueError):
        pass


# -- running -------------------------------------------------------------------------------------


async def run_sim(args: argparse.Namespace) -> int:
    """Run until SIGINT/SIGTERM; 0 on a clean stop, 1 if the sim could not start."""
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    service = SimService(
        seed=args.seed,
        time_scale=args.time_scale,
        workdir=args.workdir,
        host=args.host,
        port=args.port,
        fps=args.fps,
    )
    ports_path = Path(args.ports_json) if args.ports_json else None
    ports: dict[str, str] = {}
    try:
        try:
            ports = await service.start()
        except OSError as e:
            log.error("event=start_failed host=%s port=%s error=%s", args.host, args.port, str(e))
            return 1
        if ports_path is not None:
            write_ports_file(ports_path, ports)
        print(json.dumps(ports), flush=True)
        log.info(
            "event=sim_ready control=%s workdir=%s ports_json=%s",
            service.control_url,
            str(service.workdir),
            str(ports_path),
        )
        await stop.wait()
        log.info("event=sim_stopping")
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
        if ports_path is not None and ports:
            _remove_ports_file(ports_path, ports)
        await service.close()
    return 0


def main_sim(args: argparse.Namespace) -> int:
    try:
        return asyncio.run(run_sim(args))
    except KeyboardInterrupt:  # a second Ctrl-C while shutting down
        return 130


def _non_negative(text: str) -> float:
    v = float(text)
    if not v >= 0 or not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return v


def _positive(text: str) -> float:
    v = float(text)
    if not v > 0 or not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return v


DEFAULT_PORTS_JSON = "/tmp/graspd-sim/ports.json"


def _port(text: str) -> int:
    v = int(text)
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"must be 0-65535, got {text}")
    return v


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--ports-json",
        metavar="PATH",
        default=DEFAULT_PORTS_JSON,
        help=f"write the ports file here (default {DEFAULT_PORTS_JSON}, which "
        "config/external-sim.toml reads)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated rig (default 0)")
    p.add_argument(
        "--time-scale",
        type=_non_negative,
        default=1.0,
        metavar="X",
        help="wall seconds per device second (1 real time, 0.1 ten times faster, 0 instant)",
    )
    p.add_argument(
        "--workdir", metavar="DIR", help="folder for the pty symlinks (default: a temp folder)"
    )
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=_port, default=0, help="port to bind (default 0: any free)")
    p.add_argument(
        "--fps", type=_positive, default=DEFAULT_FPS, help="camera frame rate cap (default 25)"
    )


def add_sim_parser(
    subparsers: argparse._SubParsersAction[argparse.ArgumentParser],
    parents: Sequence[argparse.ArgumentParser] = (),
) -> None:
    """Register ``graspd sim``; ``parents`` carries the CLI's common options (--log-level)."""
    p = subparsers.add_parser(
        "sim",
        parents=list(parents),
        help="run the simulated rig (ptys, MJPEG cameras, control API)",
        description=(
            "Run the simulated rig as a process of its own: the emulators on pseudo-terminals, "
            "the cameras as MJPEG over HTTP and a JSON control API, until SIGINT/SIGTERM."
        ),
    )
    _add_arguments(p)
    if not parents:
        _add_log_level(p)
    p.set_defaults(func=main_sim)


def _add_log_level(p: argparse.ArgumentParser) -> None:
    from server.daemon.logs import LEVELS

    p.add_argument("--log-level", choices=LEVELS, default="info", help="least severe level logged")


def cli_main(argv: Sequence[str] | None = None) -> int:
    """``graspd sim`` on its own, until server/cli.py registers it."""
    from server.daemon import logs

    parser = argparse.ArgumentParser(prog="graspd sim")
    _add_arguments(parser)
    _add_log_level(parser)
    args = parser.parse_args(argv)
    logs.configure(args.log_level)
    return main_sim(args)


if __name__ == "__main__":
    sys.exit(cli_main())
