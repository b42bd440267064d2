"""The ``graspd`` command line.

Each subcommand is an ``_add_<name>(subparsers, common)`` that sets ``func`` (taking the
parsed arguments, returning the exit code); ``build_parser`` registers them.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import logging
import signal
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from server.daemon.config import DaemonConfig

# Heavy imports (aiohttp, numpy, OpenCV, the drivers) wait until a subcommand needs them,
# so that `graspd --help` and argument errors answer at once.

Subparsers = argparse._SubParsersAction  # argparse has no public name for it

log = logging.getLogger("graspd")


def build_parser() -> argparse.ArgumentParser:
    from server.logs import LEVELS

    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--log-level", choices=LEVELS, default="info", help="least severe level logged"
    )
    parser = argparse.ArgumentParser(
        prog="graspd",
        description="Uncalibrated active-stereo reach-and-grasp daemon.",
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_serve(sub, common)
    _add_demo(sub, common)
    from server.simserve.cli import add_sim_parser

    add_sim_parser(sub, [common])
    from server.experiments.cli import add_experiment_parser

    add_experiment_parser(sub, [common])
    from server.bench.cli import add_bench_parser

    add_bench_parser(sub, [common])
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from server import logs

    logs.configure(args.log_level)
    code: int = args.func(args)
    return code


# -- serve -------------------------------------------------------------------------------------


def _add_serve(sub: Subparsers[argparse.ArgumentParser], common: argparse.ArgumentParser) -> None:
    p = sub.add_parser(
        "serve",
        parents=[common],
        help="run the daemon and its HTTP API",
        description="Run the daemon. Without --config: an embedded simulated rig.",
    )
    p.add_argument("--config", metavar="FILE", help="TOML config (default: embedded sim rig)")
    p.add_argument(
        "--rig",
        choices=("paper", "so101"),
        help="which rig (the config's [rig] kind; default paper): docs/so101.md for so101",
    )
    p.add_argument("--host", help="address to bind (default 127.0.0.1, or the config's)")
    p.add_argument("--port", type=int, help="port to bind (default 8080, or the config's)")
    p.add_argument("--token", help="require this bearer token on API requests")
    p.add_argument(
        "--viz-port", type=int, metavar="PORT", help="viser 3-D view port; 0: off (default 8081)"
    )
    p.add_argument("--record", metavar="DIR", help="record every grasp to an MCAP file in DIR")
    p.add_argument(
        "--record-all", action="store_true", help="with --record: everything, in one file"
    )
    p.add_argument(
        "--time-scale",
        type=float,
        metavar="X",
        help="simulated rig: device time per wall second (1 real speed, 0 instantaneous)",
    )
    p.add_argument(
        "--foxglove-port",
        type=int,
        metavar="PORT",
        help="serve the live view to Foxglove on PORT (the config's [foxglove], on)",
    )
    p.set_defaults(func=_serve)


def _add_demo(sub: Subparsers[argparse.ArgumentParser], common: argparse.ArgumentParser) -> None:
    from server.logs import LEVELS

    p = sub.add_parser(
        "demo",
        help="on the embedded rig: grasp the object, set it down elsewhere, again",
        description="Start the daemon on the embedded simulated rig, then grasp the object and"
        " put it down at a random free spot in view, N times; each cycle's outcome, then a"
        " summary. The simulator's truth is printed beside what the controller saw.",
    )
    p.add_argument("--cycles", type=int, default=5, metavar="N", help="cycles (default 5)")
    p.add_argument("--seed", type=int, help="the rig's seed and the spots' (default 0)")
    p.add_argument(
        "--time-scale", type=float, metavar="X", help="device time per wall second (default 1)"
    )
    # Its own --log-level: warnings only by default, the cycles' lines are the output (a
    # set_defaults here would change the shared option's default for every subcommand).
    p.add_argument("--log-level", choices=LEVELS, default="warning", help="least severe logged")
    p.set_defaults(func=_demo)


def _demo(args: argparse.Namespace) -> int:
    from server.demo_run import run

    if args.cycles < 1 or (args.time_scale is not None and not args.time_scale >= 0):
        print("graspd: --cycles must be >= 1 and --time-scale >= 0", file=sys.stderr)
        return 2
    return asyncio.run(run(args.cycles, args.seed or 0, args.time_scale))


def _port_taken(host: str, port: int) -> bool:
    """Whether ``host:port`` cannot be bound now (asked before anything starts, so that a
    second daemon says so in one line instead of after its whole start-up)."""
    import errno
    import socket

    try:
        infos = socket.getaddrinfo(
            host or None, port, type=socket.SOCK_STREAM, flags=socket.AI_PASSIVE
        )
    except OSError:
        return False  # a bad name: the real bind reports it
    for family, kind, proto, _, addr in infos[:1]:
        with socket.socket(family, kind, proto) as sock:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as aiohttp binds
            try:
                sock.bind(addr)
            except OSError as e:
                return e.errno == errno.EADDRINUSE
    return False


def _loopback(host: str) -> bool:
    import ipaddress

    try:
        return host == "localhost" or ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a name, or "" (every interface): not known to stay on this host


def _serve(args: argparse.Namespace) -> int:
    import os
    import secrets

    from server.api.auth import MAKE_TOKEN, weak_token
    from server.daemon.config import ConfigError, DaemonConfig, load_config, parse_config

    try:
        if args.config:
            config = load_config(args.config)
        elif args.rig:
            config = parse_config({"rig": {"kind": args.rig}}, "<--rig>")
            config.path = None  # built-in defaults, not a file
        else:
            config = DaemonConfig()
    except ConfigError as e:
        print(f"graspd: {e}", file=sys.stderr)
        return 2
    if args.rig and config.rig.kind != args.rig:
        print(f"graspd: --rig {args.rig}, but {args.config} says [rig] kind = "
              f"{config.rig.kind!r}", file=sys.stderr)  # fmt: skip
        return 2
    server = config.server
    if args.host is not None:
        server.host = args.host
    if args.port is not None:
        server.port = args.port
    if args.viz_port is not None:
        config.viz.port = args.viz_port
    if args.record is not None:
        config.recording.directory = args.record
    if args.record_all:
        config.recording.mode = "all"
    if args.time_scale is not None:
        if not (args.time_scale >= 0 and args.time_scale < float("inf")):
            print("graspd: --time-scale must be a finite number >= 0", file=sys.stderr)
            return 2
        config.rig.time_scale = args.time_scale
    if args.foxglove_port is not None:
        config.foxglove.enabled, config.foxglove.port = True, args.foxglove_port
    # The token: --token, else GRASPD_TOKEN, else the config's; an empty one is none.
    server.token = args.token or os.environ.get("GRASPD_TOKEN") or server.token or None
    loopback = _loopback(server.host)
    fox = config.foxglove
    if fox.enabled and not 0 <= fox.port <= 65535:
        print(f"graspd: [foxglove] port must be 0-65535, not {fox.port}", file=sys.stderr)
        return 2
    if fox.enabled and not _loopback(fox.host) and fox.host != server.host:
        # The view has no token: it goes no further than the API, which has one there.
        print(
            f"graspd: refusing to serve Foxglove on {fox.host!r}: only loopback, or the"
            f" address the API binds ({server.host!r}).",
            file=sys.stderr,
        )
        return 2
    if server.token is None and not loopback:
        print(
            f"graspd: refusing to bind {server.host!r} without a token: whoever reaches it could"
            " move the robot. Set [server] token in the config, --token or GRASPD_TOKEN."
            f" Make one with: {MAKE_TOKEN}",
            file=sys.stderr,
        )
        return 2
    weak = None if loopback or server.token is None else weak_token(server.token, repr(server.host))
    if weak is not None:
        print(f"graspd: {weak}", file=sys.stderr)
        return 2
    refused = _viz_host(config)  # before a token is made up: a configured one counts
    if refused is not None:
        print(f"graspd: {refused}", file=sys.stderr)
        return 2
    if server.port and _port_taken(server.host, server.port):
        print(
            f"graspd: port {server.port} is taken, perhaps by another graspd; use --port",
            file=sys.stderr,
        )
        return 2
    if server.token is None:
        server.token = secrets.token_urlsafe(24)
        print(f"graspd: API token for this run (none configured): {server.token}", flush=True)
    try:
        return asyncio.run(_run_daemon(config))
    except KeyboardInterrupt:  # a second Ctrl-C while shutting down
        return 130
    except Exception:
        log.exception("event=failed")
        return 1


def _viz_host(config: DaemonConfig) -> str | None:
    """Settle where the 3-D view binds (the API's address unless configured); why it may not,
    or None. The view has no token of its own: it goes beyond loopback only where the API
    does, or elsewhere with a strong token configured (a deliberate setup)."""
    from server.api.auth import MAKE_TOKEN, weak_token

    viz, server = config.viz, config.server
    if viz.host is None:
        viz.host = server.host
    if _loopback(viz.host) or viz.host == server.host:
        return None
    where = f"the 3-D view to {viz.host!r}"
    if server.token is None:
        return (
            f"refusing to bind {where} while the API binds {server.host!r} without a token:"
            " leave [viz] host unset (it follows the API) or configure [server] token"
            f" (make one with: {MAKE_TOKEN})"
        )
    return weak_token(server.token, where)


async def _run_daemon(config: DaemonConfig) -> int:
    from aiohttp import web

    from server.api import listen
    from server.api.app import make_app
    from server.composition import rig_factory
    from server.daemon.control import ControlService
    from server.daemon.supervisor import Supervisor

    loop = asyncio.get_running_loop()
    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)

    supervisor = Supervisor(config, build=rig_factory())
    control = ControlService(supervisor)
    control.install()
    runner: web.AppRunner | None = None
    components: list[Any] = []  # started after the rig, closed before it
    try:
        await supervisor.start()
        if config.viz.port:
            from server.viz import VizService

            viz_host = config.viz.host or config.server.host
            viz = VizService(supervisor, control, viz_host, config.viz.port)
            await viz.start()
            components.append(viz)
            if viz.port is not None:
                # viser moves to the next free port when the asked one is taken: GET config
                # (and with it the dashboard's 3-D tab) must name the port it is on.
                config.viz.port = viz.port
        if config.recording.directory:
            from server.recording import Recorder

            recorder = Recorder(
                supervisor,
                control,
                config.recording.directory,
                config.recording.mode,
                frame_rate_hz=config.recording.frame_rate_hz,
                jpeg_quality=config.recording.jpeg_quality,
            )
            await recorder.start()
            components.append(recorder)
        if config.foxglove.enabled:
            from server.foxglove import FoxgloveService

            fox = config.foxglove
            live = FoxgloveService(supervisor, control, fox.host, fox.port)
            try:
                await live.start()
            except RuntimeError as e:  # the SDK's bind errors
                log.error("event=foxglove_bind_failed host=%s port=%s error=%s", fox.host,
                          fox.port, e)  # fmt: skip
                return 1
            components.append(live)
        host, port = config.server.host, config.server.port
        try:
            runner, _, _ = await listen.start(
                make_app(supervisor, control=control),
                host,
                port,
                handle_signals=False,
                shutdown_timeout=2.0,  # the API ends its streams and websockets itself
                access_log_format='remote=%a request="%r" status=%s bytes=%b duration_s=%Tf',
            )
        except OSError as e:
            log.error("event=bind_failed host=%s port=%s error=%s", host, port, str(e))
            return 1
        log.info("event=listening url=%s config=%s", f"http://{host}:{port}", config.path)
        await stop.wait()
        log.info("event=stopping")
        await control.close()
        await supervisor.halt_all()
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
        if runner is not None:
            with contextlib.suppress(Exception):
                await runner.cleanup()
        # After control.close(): a grasp it cancelled has emitted its outcome to them.
        for component in reversed(components):
            with contextlib.suppress(Exception):
                await component.close()
        await supervisor.close()
    return 0
