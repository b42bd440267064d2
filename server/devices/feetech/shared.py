"""One ``FeetechBus`` per port, shared by every device whose servos are on it.

An arm and two pan-tilt heads may hang on one half-duplex bus, behind one USB adapter that
only one handle may hold (``SerialLine`` opens ports exclusively). Each device attaches by
its port and gets the same bus; the bus's line lock keeps their transactions whole. The
port is opened by the first attach (or the first after it was lost) and closed when the
last device detaches.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field

from server.devices.errors import ProtocolError
from server.devices.feetech.bus import FeetechBus
from server.devices.feetech.config import FeetechBusConfig


@dataclass
class _Shared:
    bus: FeetechBus
    users: set[str] = field(default_factory=set)
    opening: asyncio.Lock = field(default_factory=asyncio.Lock)
    """Devices start at once: one of them opens the port, the others wait for it."""


_BUSES: dict[str, _Shared] = {}


async def attach(device: str, config: FeetechBusConfig) -> FeetechBus:
    """The bus on ``config.port`` for ``device``, opened if it is not (DeviceDisconnected)."""
    entry = _BUSES.get(config.port)
    if entry is not None and entry.bus.config.baudrate != config.baudrate:
        # The first device's timeouts and retries serve all; a baud rate cannot be shared.
        raise ProtocolError(
            f"{device}: {config.port} is open at {entry.bus.config.baudrate} baud, "
            f"not {config.baudrate}"
        )
    if entry is None:
        entry = _BUSES[config.port] = _Shared(FeetechBus(config))
    entry.users.add(device)
    async with entry.opening:
        if not entry.bus.connected:
            try:
                await entry.bus.open()
            except BaseException:
                await detach(device, entry.bus)
                raise
    return entry.bus


async def detach(device: str, bus: FeetechBus) -> None:
    """``device`` is done with ``bus``; the last one out closes the port."""
    entry = _BUSES.get(bus.config.port)
    if entry is None or entry.bus is not bus:
        await bus.close()
        return
    entry.users.discard(device)
    if not entry.users:
        del _BUSES[bus.config.port]
        await bus.close()
