"""``graspd sim``'s command line: run the service until SIGINT/SIGTERM.

aiohttp, numpy, OpenCV and the rig are imported when the command runs, not when it is
registered: ``graspd --help`` should not pay for them (as ``server/cli.py`` does).
"""

from __future__ import annotations

import argparse
import asyncio
import ipaddress
import json
import logging
import math
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from server import logs
from server.simserve.ports import DEFAULT_PATH

log = logging.getLogger("graspd.sim")

DEFAULT_FPS = 25.0


def is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a name, or "" (every interface): not known to stay on this host


async def run_sim(args: argparse.Namespace) -> int:
    """Run until SIGINT/SIGTERM; 0 on a clean stop, 1 if the sim could not start."""
    from server.simserve.ports import remove_ports_file, write_ports_file
    from server.simserve.service import SimService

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
        kind=args.rig,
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
            remove_ports_file(ports_path, ports)
        await service.close()
    return 0


def main_sim(args: argparse.Namespace) -> int:
    if not is_loopback(args.host) and not args.allow_remote:
        # The control API has no token: whoever reaches it can fault the rig's devices and
        # move the scene under a daemon driving real drivers.
        print(
            f"graspd sim: refusing to bind {args.host!r}, beyond loopback: its control API has"
            " no authentication. Pass --allow-remote to do it anyway.",
            file=sys.stderr,
        )
        return 2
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


def _port(text: str) -> int:
    v = int(text)
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"must be 0-65535, got {text}")
    return v


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--ports-json",
        metavar="PATH",
        default=DEFAULT_PATH,
        help=f"write the ports file here (default {DEFAULT_PATH}, which "
        "config/external-sim.toml reads)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the simulated rig (default 0)")
    p.add_argument(
        "--rig",
        choices=("paper", "so101"),
        default="paper",
        help="which rig: paper (ptu_left, ptu_right, stand, arm) or so101 (one bus)",
    )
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
    p.add_argument(
        "--allow-remote",
        action="store_true",
        help="allow a --host beyond loopback (the control API has no authentication)",
    )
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
            "the cameras as MJPEG over HTTP and the daemon's sim control API, until "
            "SIGINT/SIGTERM."
        ),
    )
    add_arguments(p)
    if not parents:
        p.add_argument("--log-level", choices=logs.LEVELS, default="info")
    p.set_defaults(func=main_sim)


def cli_main(argv: Sequence[str] | None = None) -> int:
    """``graspd sim`` on its own (``python -m server.simserve.cli``)."""
    parser = argparse.ArgumentParser(prog="graspd sim")
    add_arguments(parser)
    parser.add_argument("--log-level", choices=logs.LEVELS, default="info")
    args = parser.parse_args(argv)
    logs.configure(args.log_level)
    return main_sim(args)


if __name__ == "__main__":
    sys.exit(cli_main())
