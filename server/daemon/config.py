"""The daemon's configuration: one TOML file, loaded strictly into typed dataclasses.

``server.tables`` converts it (msgspec, strict) and refuses unknown keys, naming key, table
and file. A section is a dataclass and a field of ``DaemonConfig``; a ``[devices.<name>]``
table's ``type`` (``server.devices.registry``) picks its settings and driver; the table's key
is the device's name everywhere (API, event log, ports file).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from server.daemon.ports import apply_ports_file, port_keys
from server.devices import names
from server.devices.camera.config import CameraConfig
from server.devices.registry import MOVERS, TYPES, device_type
from server.devices.serial_line import SerialConfig
from server.tables import ConfigError, Invalid, check_keys, convert, given_in, no_table, read_toml

__all__ = ["ConfigError", "DaemonConfig", "load_config", "parse_config"]

DEFAULT_DEVICES: dict[str, str] = dict(
    zip(names.SERIAL, ("dperception", "dperception", "isel", "movemaster"), strict=True)
)
"""The rig of the paper, name -> type: what ``[devices]`` holds when the file says nothing.
A table under one of these names without ``type`` keeps the default's type and settings."""
RIG_DEVICES: dict[str, dict[str, str]] = {
    "paper": DEFAULT_DEVICES,
    "so101": {names.ptu("left"): "sts_pan_tilt", names.ptu("right"): "sts_pan_tilt",
              names.ARM: "so101"},
}  # fmt: skip
"""Each ``[rig] kind``'s devices: the SO-101 rig has its heads on a fixed frame, no stand."""
CAMERA_SIDES = names.SIDES
camera_name = names.camera


# -- the configuration --------------------------------------------------------------------


@dataclass
class ServerConfig:
    host: str = "127.0.0.1"
    """Loopback by default: the API moves a robot, so exposing it is a deliberate choice."""
    port: int = 8080
    token: str | None = None
    """Mutating requests carry ``Authorization: Bearer <token>``. Unset: ``--token``,
    ``GRASPD_TOKEN``, else one generated and printed at start."""
    protect_reads: bool = False
    """Require the token on read routes (state, events, streams) too."""
    cors_origins: list[str] = field(default_factory=list)
    """Origins allowed cross-origin access to the API; empty: CORS off."""
    telemetry_hz: float = 20.0
    """Default websocket telemetry rate (a client may ask for less)."""
    allowed_origins: list[str] = field(default_factory=list)
    """Origins besides the dashboard's own whose pages may open the websocket."""
    allowed_hosts: list[str] = field(default_factory=list)
    """Host names answered besides loopback names and IP addresses (against DNS rebinding)."""
    max_connections: int = 2048
    """TCP connections held at once; beyond, the one idle longest is closed."""
    max_websockets: int = 64
    """Websockets open at once (8 of them kept for sessions with the token)."""


@dataclass
class RigConfig:
    kind: Literal["paper", "so101"] = "paper"
    """Which rig: the paper's (PTUs, ISEL stand, Movemaster) or the SO-101 on a Feetech bus
    with servo heads (docs/so101.md). It picks the devices' defaults and the simulated rig."""
    simulated: bool = True
    """Run the simulated rig inside the daemon (so nothing real moves by accident); ``false``:
    drive the ports below, real hardware or a ``graspd sim``."""
    seed: int = 0
    """Seed of the embedded simulated rig."""
    time_scale: float = 1.0
    """Device time to wall time of the embedded simulated rig (0.1: ten times faster)."""
    render_process: bool = True
    """Render the embedded rig's frames in a worker process, as a real rig's come from outside;
    ``false``: in the daemon's threads, holding the GIL the loops need (jitter p99 5 ms, not 1)."""
    ports_file: str | None = None
    """JSON written by ``graspd sim``: its pty paths and camera URLs fill the serial ports and
    camera sources. Relative to the config file's folder; ``~`` and ``$VARS`` expand."""
    sim_control: str | None = field(default=None, init=False)
    """The external simulator's control URL, from the ports file only (the loader refuses it)."""


def default_devices(rig: str = "paper") -> dict[str, Any]:
    out = {name: device_type(kind).config() for name, kind in RIG_DEVICES[rig].items()}
    if rig == "so101":  # the right head's servos by default
        out[names.ptu("right")] = dataclasses.replace(out[names.ptu("right")], ids=(9, 10))
    return out


@dataclass
class CamerasConfig:
    """Each side typed by its ``type``; a camera type's settings extend ``CameraConfig``."""

    left: CameraConfig = field(default_factory=lambda: CameraConfig(source="0"))
    right: CameraConfig = field(default_factory=lambda: CameraConfig(source="1"))


@dataclass
class ControlConfig:
    """What the control loops start with (they read it; the API may change it at run time)."""

    vergence_at_start: bool = True
    """Keep both cameras fixating the object from the start."""
    grasp_method: Literal["paper", "lsq", "adaptive"] = "lsq"
    """How the reach is computed: the paper's equations, least squares (the fewest
    repetitions on a rig whose stripes are as told), or adaptive (learns what is off)."""
    k_x: float = 0.6
    k_y: float = 0.6
    k_z: float = 0.6
    """Gains of the look-and-move step per axis (fraction of the estimated error)."""
    d_x_mm: float = 40.0
    """The reference point's offset before the object, toward the arm's base."""
    tolerance_mm: float = 1.0
    """The loop stops when every axis is within this of the reference point."""
    max_repetitions: int = 30
    """The loop gives up after this many look-and-move steps."""
    watchdog_stall_s: float = 10.0
    """A loop that moves devices and does not look for this long is stuck: every mover is
    halted and latched. Longer than any motion plus a look (an arm move takes up to ~1 s)."""


@dataclass
class VizConfig:
    host: str | None = None
    """The 3-D view's address; unset: where the API binds. It has no token of its own: an
    address beyond loopback needs a [server] token."""
    port: int = 8081
    """0: no 3-D view."""


@dataclass
class RecordingConfig:
    directory: str | None = None
    """Record to MCAP files (Foxglove opens them) in this folder; unset: no recording."""
    mode: Literal["grasps", "all"] = "grasps"
    """One file per grasp, or everything in one file."""
    frame_rate_hz: float = 5.0
    """Camera frames recorded per second and camera."""
    jpeg_quality: int = 80


@dataclass
class FoxgloveConfig:
    enabled: bool = False
    """Serve the live view to Foxglove (its websocket protocol, read-only); off by default."""
    host: str = "127.0.0.1"
    """Loopback by default; another address only where ``[server]`` binds too."""
    port: int = 8765
    """Foxglove's usual port; 0: any free one."""


@dataclass
class DaemonConfig:
    server: ServerConfig = field(default_factory=ServerConfig)
    rig: RigConfig = field(default_factory=RigConfig)
    devices: dict[str, Any] = field(default_factory=default_devices)
    """Name -> the settings dataclass of its type (``type`` says which)."""
    cameras: CamerasConfig = field(default_factory=CamerasConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    viz: VizConfig = field(default_factory=VizConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    foxglove: FoxgloveConfig = field(default_factory=FoxgloveConfig)
    path: str | None = field(default=None, init=False, compare=False)
    """The file it was loaded from (None: built-in defaults); not a key."""

    def serial_configs(self) -> dict[str, SerialConfig]:
        """The devices on a serial line, by name."""
        return {
            name: cfg.serial
            for name, cfg in self.devices.items()
            if isinstance(getattr(cfg, "serial", None), SerialConfig)
        }


# -- loading -----------------------------------------------------------------------------------


def load_config(path: str | os.PathLike[str]) -> DaemonConfig:
    """Read, check and complete a config file; raises ConfigError naming the file."""
    return parse_config(read_toml(path), path)


def parse_config(
    data: Mapping[str, Any], path: str | os.PathLike[str] = "<config>"
) -> DaemonConfig:
    """Build a DaemonConfig from a parsed TOML document (``path`` names it in errors)."""
    try:
        rest = {k: v for k, v in data.items() if k not in ("devices", "cameras")}
        config = convert(DaemonConfig, rest, base=DaemonConfig())
        config.devices = _typed(
            data.get("devices", {}), default_devices(config.rig.kind), "devices", MOVERS
        )
        cams = data.get("cameras", {})
        check_keys(
            CamerasConfig, {k: {} for k in cams} if isinstance(cams, Mapping) else cams, "cameras"
        )
        sides = _typed(cams, vars(CamerasConfig()), "cameras", ("camera",))
        config.cameras = CamerasConfig(**sides)
        _check_rig(config, data)
        if config.rig.ports_file is not None:
            config = apply_ports_file(config, data, Path(path).parent)
    except Invalid as e:
        raise ConfigError(path, str(e)) from None
    config.path = str(path)
    return config


def _typed(tables: Any, defaults: dict[str, Any], section: str, families: tuple[str, ...]) -> Any:
    """Each ``[<section>.<name>]`` table converted by its ``type``'s settings dataclass, over
    the default of its name if that has the same type."""
    if not isinstance(tables, Mapping):
        raise no_table(section, "", tables)
    out = dict(defaults)
    for name, table in tables.items():
        if not isinstance(table, Mapping):
            raise no_table(name, section, table)
        default = out.get(name)
        kind = table.get("type", default.type if default is not None else None)
        if not isinstance(kind, str):
            known = ", ".join(sorted(TYPES))
            raise Invalid(f"[{section}.{name}] needs a 'type' (one of {known})")
        try:
            cls = device_type(kind, families).config
        except KeyError as e:
            raise Invalid(f"key 'type' in [{section}.{name}]: {e.args[0]}") from None
        base = default if default is not None and default.type == kind else cls()
        out[name] = convert(cls, table, base=base, table=f"{section}.{name}")
    return out


def _check_rig(config: DaemonConfig, data: Mapping[str, Any]) -> None:
    rig = config.rig
    if rig.time_scale < 0:
        raise Invalid("key 'time_scale' in [rig] must be >= 0")
    if not config.control.watchdog_stall_s > 0:
        raise Invalid("key 'watchdog_stall_s' in [control] must be > 0")
    if not 0 <= config.server.port <= 65535:
        raise Invalid("key 'port' in [server] must be 0-65535")
    if rig.simulated:
        if rig.ports_file is not None:
            raise Invalid("[rig] has a ports_file but simulated = true; set simulated = false")
        given = [".".join(k[:-1]) for _, k in port_keys(config) if given_in(data, *k)]
        if given:  # ports given, simulated left at its default: most likely a forgotten line
            msg = f"[{given[0]}] sets a port or source, but [rig] simulated is true (the default)"
            raise Invalid(msg + "; set simulated = false to use real ports")
        return
    if rig.ports_file is None:
        for name, serial in config.serial_configs().items():
            if not serial.port:
                raise Invalid(f"missing key 'port' in [devices.{name}.serial]")
