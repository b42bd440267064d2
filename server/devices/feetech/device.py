"""What every device made of servos on a shared Feetech bus does the same way.

The SO-101 arm and the STS pan-tilt head are each a ``ServoGroup`` on a bus that other
devices may share (``shared``): they attach to it at connect and detach at disconnect,
hold torque where the servos stand to home, poll the present counts and the moving flags,
and halt by setting every goal to where the servo is. Only what they learn from the servos'
angle limits differs (``_learn_limits``), and what the counts mean.
"""

from __future__ import annotations

from typing import Protocol

from server.devices.base import Gate
from server.devices.errors import NotReady
from server.devices.feetech import shared
from server.devices.feetech.bus import FeetechBus
from server.devices.feetech.config import FeetechBusConfig
from server.devices.feetech.group import ServoGroup


class ServoDeviceConfig(Protocol):
    @property
    def acceleration(self) -> int: ...

    def bus(self) -> FeetechBusConfig: ...


class ServoGroupDevice:
    """The ``Device`` hooks of a servo group on a shared bus; mixed in before the contract
    (``class So101Arm(ServoGroupDevice, ArmBase)``)."""

    name: str
    config: ServoDeviceConfig
    homing_gate: Gate

    def _init_servos(self, ids: tuple[int, ...]) -> None:
        self.group = ServoGroup(self.name, ids)
        self.servo_bus: FeetechBus | None = None
        self._raw: dict[int, int] | None = None
        """The present counts by servo id, as last read."""
        self._halts = 0
        """Bumped by each halt: a wait on a motion that a halt ended stops waiting."""

    def _bus(self) -> FeetechBus:
        if self.servo_bus is None or not self.servo_bus.connected:
            raise NotReady(f"{self.name}: the bus is not open")
        return self.servo_bus

    def _learn_limits(self, servo: dict[int, tuple[int, int]]) -> None:
        """The servos' own angle limits (min, max counts by id), read at connect."""

    async def _connect(self) -> None:
        self.servo_bus = await shared.attach(self.name, self.config.bus())
        self._learn_limits(await self.group.check(self.servo_bus))
        self._raw = await self.group.present(self.servo_bus)

    async def _disconnect(self) -> None:
        bus, self.servo_bus = self.servo_bus, None
        if bus is not None:
            await shared.detach(self.name, bus)

    async def _home(self) -> None:
        self._raw = await self.group.hold(
            self._bus(), self.config.acceleration, self.homing_gate.check
        )

    async def _poll(self) -> bool:
        bus = self._bus()
        self._raw = await self.group.present(bus)
        return await self.group.moving(bus)

    async def _halt(self) -> None:
        self._halts += 1
        await self.group.halt(self._bus())

    async def _recover(self) -> None:
        self._raw = await self.group.present(self._bus())
