"""The daemon's configuration: one TOML file, loaded strictly into typed dataclasses.

``build`` is a generic loader: it overlays a TOML table on a dataclass (or on a default
instance of it), checks every value against the field's annotation and refuses keys it
does not know, naming the key, the table and the file. A misspelt key is an error rather
than a silently ignored setting: on a rig that moves, a default taken by mistake is a
hazard.
"""

from __future__ import annotations

import dataclasses
import difflib
import enum
import json
import os
import tomllib
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar

from server.devices.arm.movemaster.config import ArmConfig
from server.devices.camera.config import CameraConfig
from server.devices.ptu.dperception.config import PtuConfig
from server.devices.serial_line import SerialConfig
from server.devices.stand.isel.config import StandConfig

T = TypeVar("T")

SERIAL_DEVICES = ("ptu_left", "ptu_right", "stand", "arm")
CAMERA_SIDES = ("left", "right")


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names the file and the key."""

    def __init__(self, file: str | os.PathLike[str], message: str) -> None:
        self.file = str(file)
        self.detail = message
        super().__init__(f"config error in {file}: {message}")


class _Invalid(Exception):
    """Raised while building; ``load`` adds the file name."""


# -- the configuration --------------------------------------------------------------------


@dataclass
class ServerConfig:
    host: str = "127.0.0.1"
    """Loopback by default: the API moves a robot, so exposing it is a deliberate choice."""
    port: int = 8080
    token: str | None = None
    """Mutating API requests must carry ``Authorization: Bearer <token>``. Unset: taken from
    ``--token`` or ``GRASPD_TOKEN``, else generated and printed at start."""
    protect_reads: bool = False
    """Require the token on read routes (state, events, streams) too."""
    cors_origins: list[str] = field(default_factory=list)
    """Origins allowed cross-origin access to the API; empty: CORS off."""
    telemetry_hz: float = 20.0
    """Default websocket telemetry rate (a client may ask for less)."""


@dataclass
class RigConfig:
    simulated: bool = True
    """Run the simulated rig inside the daemon (the default, so that nothing real moves by
    accident). ``false``: drive the ports below, real hardware or a ``graspd sim``."""
    seed: int = 0
    """Seed of the embedded simulated rig."""
    time_scale: float = 1.0
    """Device time to wall time of the embedded simulated rig (0.1: ten times faster)."""
    render_process: bool = True
    """Render the embedded rig's camera frames in a worker process, as a real rig's come from
    outside the daemon; ``false``: in the daemon's own threads, where the renderer's Python
    holds the GIL the control loops need (tick jitter p99 about 5 ms against 1)."""
    ports_file: str | None = None
    """JSON written by ``graspd sim``: its pty paths and camera URLs fill the serial ports and
    camera sources. Relative to the config file's folder; ``~`` and ``$VARS`` expand."""
    sim_control: str | None = None
    """The external simulator's control URL (from the ports file's ``control``)."""


def _serial(**kw: Any) -> SerialConfig:
    # No port: the embedded rig and a ports file fill it in; otherwise it must be set.
    return SerialConfig(port="", **kw)


@dataclass
class DevicesConfig:
    ptu_left: PtuConfig = field(default_factory=lambda: PtuConfig("ptu_left", _serial()))
    ptu_right: PtuConfig = field(default_factory=lambda: PtuConfig("ptu_right", _serial()))
    stand: StandConfig = field(default_factory=lambda: StandConfig("stand", _serial()))
    arm: ArmConfig = field(
        # The real Movemaster's framing; the simulators' ptys always run 8N1.
        default_factory=lambda: ArmConfig("arm", _serial(bytesize=7, parity="E", stopbits=2))
    )


@dataclass
class CamerasConfig:
    left: CameraConfig = field(default_factory=lambda: CameraConfig("camera_left", "0"))
    right: CameraConfig = field(default_factory=lambda: CameraConfig("camera_right", "1"))


@dataclass
class ControlConfig:
    """What the control loops start with (they read it; the API may change it at run time)."""

    vergence_at_start: bool = True
    """Keep both cameras fixating the object from the start."""
    grasp_method: Literal["paper", "lsq", "adaptive"] = "adaptive"
    """How the reach is computed: the paper's equations, least squares, or adaptive."""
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
    """A control loop that moves devices and does not look for this long is stuck: every
    moving device is halted and latched. Longer than any one motion plus a look at the
    configured speeds (an arm move at speed 5 takes at most about a second)."""


@dataclass
class VizConfig:
    host: str = "127.0.0.1"
    """The 3-D view's address: loopback by default (the view has no token)."""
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
    devices: DevicesConfig = field(default_factory=DevicesConfig)
    cameras: CamerasConfig = field(default_factory=CamerasConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    viz: VizConfig = field(default_factory=VizConfig)
    recording: RecordingConfig = field(default_factory=RecordingConfig)
    foxglove: FoxgloveConfig = field(default_factory=FoxgloveConfig)
    path: str | None = field(default=None, compare=False)
    """The file it was loaded from (None: built-in defaults); not a key of the file."""

    def serial_configs(self) -> dict[str, SerialConfig]:
        d = self.devices
        return {
            "ptu_left": d.ptu_left.serial,
            "ptu_right": d.ptu_right.serial,
            "stand": d.stand.serial,
            "arm": d.arm.serial,
        }


# Names are the tables': the API, the event log and the ports file all key on them.
_FIXED = {
    **{f"devices.{n}.name": "the device's name is its table's" for n in SERIAL_DEVICES},
    **{f"cameras.{s}.name": f"the camera's name is camera_{s}" for s in CAMERA_SIDES},
    "rig.sim_control": "it comes from the ports_file",
    "path": "it is the config file's own path",
}


# -- loading -----------------------------------------------------------------------------------


def load_config(path: str | os.PathLike[str]) -> DaemonConfig:
    """Read, check and complete a config file; raises ConfigError naming the file."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise ConfigError(path, "no such file") from None
    except OSError as e:
        raise ConfigError(path, f"cannot read: {e.strerror or e}") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(path, f"not valid TOML: {e}") from None
    return parse_config(data, path)


def parse_config(
    data: Mapping[str, Any], path: str | os.PathLike[str] = "<config>"
) -> DaemonConfig:
    """Build a DaemonConfig from a parsed TOML document (``path`` names it in errors)."""
    try:
        config = build(DaemonConfig, data, base=DaemonConfig(), fixed=_FIXED)
        _check_rig(config, data)
        if config.rig.ports_file is not None:
            config = _apply_ports_file(config, data, Path(path).parent)
    except _Invalid as e:
        raise ConfigError(path, str(e)) from None
    config.path = str(path)
    return config


def load_dataclass(cls: type[T], path: str | os.PathLike[str]) -> T:
    """Any typed settings dataclass from a TOML file, as strict as the daemon's config."""
    path = Path(path)
    try:
        with path.open("rb") as f:
            data = tomllib.load(f)
        return build(cls, data, base=cls())
    except FileNotFoundError:
        raise ConfigError(path, "no such file") from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(path, f"not valid TOML: {e}") from None
    except _Invalid as e:
        raise ConfigError(path, str(e)) from None


def _explicit(data: Mapping[str, Any], *keys: str) -> bool:
    """Whether the document itself sets the dotted key (not a default)."""
    node: Any = data
    for k in keys:
        if not isinstance(node, Mapping) or k not in node:
            return False
        node = node[k]
    return True


def _port_keys() -> list[tuple[str, tuple[str, ...]]]:
    keys: list[tuple[str, tuple[str, ...]]]
    keys = [(n, ("devices", n, "serial", "port")) for n in SERIAL_DEVICES]
    keys += [(f"camera_{s}", ("cameras", s, "source")) for s in CAMERA_SIDES]
    return keys


def _check_rig(config: DaemonConfig, data: Mapping[str, Any]) -> None:
    rig = config.rig
    if rig.time_scale < 0:
        raise _Invalid("key 'time_scale' in [rig] must be >= 0")
    if not config.control.watchdog_stall_s > 0:
        raise _Invalid("key 'watchdog_stall_s' in [control] must be > 0")
    if not 0 <= config.server.port <= 65535:
        raise _Invalid("key 'port' in [server] must be 0-65535")
    if rig.simulated:
        if rig.ports_file is not None:
            raise _Invalid("[rig] has a ports_file but simulated = true; set simulated = false")
        given = [".".join(k[:-1]) for _, k in _port_keys() if _explicit(data, *k)]
        if given:
            # Ports given but simulated left at its default: most likely a forgotten line.
            raise _Invalid(
                f"[{given[0]}] sets a port or source, but [rig] simulated is true (the default);"
                " set simulated = false to use real ports"
            )
        return
    if rig.ports_file is None:
        for name, serial in config.serial_configs().items():
            if not serial.port:
                raise _Invalid(f"missing key 'port' in [devices.{name}.serial]")


def _apply_ports_file(
    config: DaemonConfig, data: Mapping[str, Any], base_dir: Path
) -> DaemonConfig:
    assert config.rig.ports_file is not None
    ports_path = Path(os.path.expandvars(os.path.expanduser(config.rig.ports_file)))
    if not ports_path.is_absolute():
        ports_path = base_dir / ports_path
    try:
        ports = json.loads(ports_path.read_text())
    except FileNotFoundError:
        raise _Invalid(f"ports_file {ports_path} not found (is `graspd sim` running?)") from None
    except (OSError, ValueError) as e:
        raise _Invalid(f"ports_file {ports_path} is not readable JSON: {e}") from None
    if not isinstance(ports, dict):
        raise _Invalid(f"ports_file {ports_path} must hold a JSON object")
    for key, dotted in _port_keys():
        if _explicit(data, *dotted):
            where = ".".join(dotted[:-1])
            raise _Invalid(
                f"key '{dotted[-1]}' in [{where}] is also given by the ports_file; remove one"
            )
        if not isinstance(ports.get(key), str):
            raise _Invalid(f"ports_file {ports_path} lacks a string '{key}'")
    control = ports.get("control")
    d, c = config.devices, config.cameras

    def port(cfg: Any, key: str) -> Any:
        # The simulators' ends are ptys, which cannot hold parity: always 8N1 there.
        serial = dataclasses.replace(
            cfg.serial, port=ports[key], bytesize=8, parity="N", stopbits=1
        )
        return dataclasses.replace(cfg, serial=serial)

    return dataclasses.replace(
        config,
        rig=dataclasses.replace(
            config.rig, sim_control=control if isinstance(control, str) else None
        ),
        devices=DevicesConfig(
            ptu_left=port(d.ptu_left, "ptu_left"),
            ptu_right=port(d.ptu_right, "ptu_right"),
            stand=port(d.stand, "stand"),
            arm=port(d.arm, "arm"),
        ),
        cameras=CamerasConfig(
            left=dataclasses.replace(c.left, source=ports["camera_left"]),
            right=dataclasses.replace(c.right, source=ports["camera_right"]),
        ),
    )


# -- the generic loader -------------------------------------------------------------------------


def build(
    cls: type[T],
    data: Mapping[str, Any],
    *,
    base: T | None = None,
    table: str = "",
    fixed: Mapping[str, str] | None = None,
) -> T:
    """A ``cls`` from the table ``data``, overlaid on ``base`` when given.

    Fields the table leaves out keep ``base``'s value, else the field's default; a field
    with neither is a missing key. ``fixed`` maps dotted keys that may not be set to why.
    Raises ``_Invalid`` with a message naming the key and the table.
    """
    fixed = fixed or {}
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
    where = f"in [{table}]" if table else "at the top level"
    for key in data:
        dotted = f"{table}.{key}" if table else key
        if key not in fields:
            close = difflib.get_close_matches(key, list(fields), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise _Invalid(f"unknown key '{key}' {where}{hint}")
        if dotted in fixed:
            raise _Invalid(f"key '{key}' {where} cannot be set: {fixed[dotted]}")
    kwargs: dict[str, Any] = {}
    for name, f in fields.items():
        current = getattr(base, name) if base is not None else _default(f)
        if name in data:
            kwargs[name] = _convert(hints[name], data[name], name, table, current, fixed)
        elif current is not dataclasses.MISSING:
            kwargs[name] = current
        else:
            raise _Invalid(f"missing key '{name}' {where}")
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as e:
        raise _Invalid(f"[{table}]: {e}" if table else str(e)) from None


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


_TOML_KINDS = {
    bool: "a boolean",
    int: "an integer",
    float: "a float",
    str: "a string",
    list: "an array",
    dict: "a table",
}


def _kind(value: Any) -> str:
    kind = next((k for t, k in _TOML_KINDS.items() if isinstance(value, t)), None)
    return kind or f"a {type(value).__name__}"


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _describe(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if tp is bool:
        return "true or false"
    if tp is int:
        return "an integer"
    if tp is float:
        return "a number"
    if tp in (str, Path):
        return "a string"
    if origin is Literal:
        return "one of " + ", ".join(repr(a) for a in typing.get_args(tp))
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return "one of " + ", ".join(repr(m.value) for m in tp)
    if dataclasses.is_dataclass(tp):
        return "a table"
    if origin in (tuple, list):
        return "an array"
    if origin is dict:
        return "a table"
    return str(tp)


def _convert(
    tp: Any,
    value: Any,
    key: str,
    table: str,
    current: Any,
    fixed: Mapping[str, str],
) -> Any:
    where = f"in [{table}]" if table else "at the top level"
    subtable = f"{table}.{key}" if table else key

    def wrong() -> _Invalid:
        return _Invalid(
            f"key '{key}' {where} must be {_describe(tp)}, not {_kind(value)} ({_shown(value)})"
        )

    origin = typing.get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(tp) if a is not type(None)]
        # TOML has no null: an optional key is simply left out.
        if len(options) == 1:
            return _convert(options[0], value, key, table, current, fixed)
        for option in options:
            try:
                return _convert(option, value, key, table, current, fixed)
            except _Invalid:
                continue
        raise wrong()
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, Mapping):
            raise wrong()
        base = current if dataclasses.is_dataclass(current) else None
        return build(tp, value, base=base, table=subtable, fixed=fixed)
    if tp is bool:
        if isinstance(value, bool):
            return value
        raise wrong()
    if tp is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise wrong()
    if tp is float:
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return float(value)
        raise wrong()
    if tp is str:
        if isinstance(value, str):
            return value
        raise wrong()
    if tp is Path:
        if isinstance(value, str):
            return Path(value)
        raise wrong()
    if origin is Literal:
        if any(value == a and type(value) is type(a) for a in typing.get_args(tp)):
            return value
        raise wrong()
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        try:
            return tp(value)
        except ValueError:
            raise wrong() from None
    if origin in (tuple, list):
        if not isinstance(value, list):
            raise wrong()
        args = typing.get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(value) != len(args):
                raise _Invalid(f"key '{key}' {where} must hold {len(args)} items, not {len(value)}")
            item_types = list(args)
        else:
            item_types = [args[0] if args else Any] * len(value)
        items = [
            _convert(t, v, f"{key}[{i}]", table, dataclasses.MISSING, fixed)
            for i, (t, v) in enumerate(zip(item_types, value, strict=True))
        ]
        return tuple(items) if origin is tuple else items
    if origin is dict:
        if not isinstance(value, Mapping):
            raise wrong()
        key_type, value_type = typing.get_args(tp) or (str, Any)
        if key_type is not str:
            raise _Invalid(f"key '{key}' {where}: unsupported key type {key_type}")
        return {
            k: _convert(value_type, v, k, subtable, dataclasses.MISSING, fixed)
            for k, v in value.items()
        }
    raise _Invalid(f"key '{key}' {where} has a type the loader does not support: {tp}")
