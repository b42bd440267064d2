"""Where each serial device and camera is: ``[rig] ports_file`` (written by ``graspd sim``)
fills the ports, and the embedded simulated rig's ptys replace them (``on_ports``)."""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from server.devices import names
from server.tables import Invalid, given_in

if TYPE_CHECKING:
    from server.daemon.config import DaemonConfig


def port_key(config: DaemonConfig, name: str) -> str:
    """The ports-file key of a serial device: its name, or its bus's (``PORT_KEY``) when
    several devices share one line."""
    return str(getattr(config.devices[name], "PORT_KEY", name))


def port_keys(config: DaemonConfig) -> list[tuple[str, tuple[str, ...]]]:
    """Ports-file key -> where the config holds it, for every serial device and camera."""
    keys: list[tuple[str, tuple[str, ...]]]
    keys = [
        (port_key(config, n), ("devices", n, "serial", "port")) for n in config.serial_configs()
    ]
    keys += [(names.camera(s), ("cameras", s, "source")) for s in names.SIDES]
    return keys


def on_ports(config: DaemonConfig, ports: Mapping[str, str]) -> DaemonConfig:
    """A copy with every serial device on the simulator's pty of its name (8N1: a pty cannot
    hold parity, whatever a real device's framing) and each camera on its stream, if given."""
    devices = dict(config.devices)
    for name in config.serial_configs():
        cfg = devices[name]
        serial = dataclasses.replace(
            cfg.serial, port=ports[port_key(config, name)], bytesize=8, parity="N", stopbits=1
        )
        devices[name] = dataclasses.replace(cfg, serial=serial)
    cams = config.cameras
    sources = {s: ports[names.camera(s)] for s in names.SIDES if names.camera(s) in ports}
    moved = {s: dataclasses.replace(getattr(cams, s), source=v) for s, v in sources.items()}
    cameras = dataclasses.replace(cams, **moved)
    out = dataclasses.replace(config, devices=devices, cameras=cameras)
    out.path = config.path  # not an __init__ field: replace does not carry it
    return out


def apply_ports_file(config: DaemonConfig, data: Mapping[str, Any], base_dir: Path) -> DaemonConfig:
    assert config.rig.ports_file is not None
    ports_path = Path(os.path.expandvars(os.path.expanduser(config.rig.ports_file)))
    if not ports_path.is_absolute():
        ports_path = base_dir / ports_path
    try:
        ports = json.loads(ports_path.read_text())
    except FileNotFoundError:
        raise Invalid(f"ports_file {ports_path} not found (is `graspd sim` running?)") from None
    except (OSError, ValueError) as e:
        raise Invalid(f"ports_file {ports_path} is not readable JSON: {e}") from None
    if not isinstance(ports, dict):
        raise Invalid(f"ports_file {ports_path} must hold a JSON object")
    for key, dotted in port_keys(config):
        if given_in(data, *dotted):
            where = ".".join(dotted[:-1])
            raise Invalid(
                f"key '{dotted[-1]}' in [{where}] is also given by the ports_file; remove one"
            )
        if not isinstance(ports.get(key), str):
            raise Invalid(f"ports_file {ports_path} lacks a string '{key}'")
    control = ports.get("control")
    config.rig.sim_control = control if isinstance(control, str) else None
    return on_ports(config, ports)
