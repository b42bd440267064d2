"""Device types by name: the ``type`` key of a ``[devices.<name>]`` table picks one.

As lerobot registers robot configs under a type name and Moonraker looks device plugins up
in a map keyed by type, a device type here is a folder (``config.py``: its settings
dataclass; ``driver.py``: its driver; ``__init__.py``: ``DEVICE = DeviceType(...)``) plus one
line in ``TYPES``. The folder is imported only when a config names its type.
"""

from __future__ import annotations

import difflib
import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from server.devices.base import Device
from server.devices.events import EventBus

TYPES: dict[str, str] = {
    "movemaster": "server.devices.arm.movemaster",
    "dperception": "server.devices.ptu.dperception",
    "isel": "server.devices.stand.isel",
    "opencv": "server.devices.camera.opencv",
}
"""Type name -> the module (a model's folder) that declares ``DEVICE``."""


@dataclass(frozen=True)
class DeviceType:
    family: str
    """The contract its driver keeps: ``arm``, ``ptu``, ``stand`` or ``camera``
    (``server.devices.<family>.base``). Cameras are the ``[cameras.*]`` tables' types; the
    others the ``[devices.*]`` tables'."""
    config: type
    """Its settings dataclass: the fields of its ``[devices.<name>]`` table, ``type`` included."""
    driver: Callable[[str, Any, EventBus], Device]
    """``driver(name, config, bus)``: the device, not yet started."""


def register(name: str, module: str) -> None:
    """Add a type (for code outside this package, tests among it); a name is taken once."""
    if name in TYPES and TYPES[name] != module:
        raise ValueError(f"device type {name!r} is already registered to {TYPES[name]}")
    TYPES[name] = module


MOVERS = ("arm", "ptu", "stand")
"""The families of ``[devices.*]`` tables; a camera's table is one of ``[cameras.*]``."""


def device_type(name: str, families: tuple[str, ...] | None = None) -> DeviceType:
    """The type registered as ``name``; ``KeyError`` naming the known ones if none is, or,
    given ``families``, if the type is of another family (a camera in ``[devices]``)."""
    module = TYPES.get(name)
    if module is None:
        close = difflib.get_close_matches(name, list(TYPES), n=1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        raise KeyError(f"no device type {name!r} ({hint}known: {', '.join(sorted(TYPES))})")
    declared = importlib.import_module(module).DEVICE
    if not isinstance(declared, DeviceType):
        raise TypeError(f"{module}.DEVICE is not a DeviceType")
    if families is not None and declared.family not in families:
        raise KeyError(f"{name!r} is a {declared.family} type, not {' or '.join(families)}")
    return declared


def type_of(config: Any) -> str:
    """The type name a device table was built for (its ``type`` field)."""
    return str(config.type)
