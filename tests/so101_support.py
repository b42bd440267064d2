"""Fixtures of the SO-101 tests: one Feetech bus emulator on a pty carrying the arm's six
servos and both heads' four, and drivers on it, as on the real rig's one bus."""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Any

from conftest import until

from server.devices.arm.so101.config import So101Config
from server.devices.arm.so101.driver import So101Arm
from server.devices.base import Device
from server.devices.events import DeviceState
from server.devices.ptu.sts.config import StsPanTiltConfig
from server.devices.ptu.sts.driver import StsPanTilt
from server.devices.serial_line import SerialConfig
from server.sim.clock import SimClock
from server.sim.emulators.feetech import FeetechBusEmulator

IDS = range(1, 11)


@contextlib.asynccontextmanager
async def bus_emulator(
    path: Path, time_scale: float = 0.0, positions: dict[int, int] | None = None
) -> AsyncIterator[FeetechBusEmulator]:
    emu = FeetechBusEmulator(SimClock(time_scale), IDS, positions=positions)
    await emu.start(path)
    try:
        yield emu
    finally:
        await emu.close()


def serial(port: str) -> SerialConfig:
    # 0.3 s: a loaded host (two cores, several test runs) can hold a reply that long.
    return SerialConfig(port=port, baudrate=1_000_000, timeout_s=0.3)


def arm_on(port: str, **settings: Any) -> So101Arm:
    settings.setdefault("poll_interval_s", 0.05)
    return So101Arm("arm", So101Config(serial=serial(port), **settings))


def head_on(port: str, side: str = "left", **settings: Any) -> StsPanTilt:
    ids = (7, 8) if side == "left" else (9, 10)
    settings.setdefault("poll_interval_s", 0.05)
    return StsPanTilt(f"ptu_{side}", StsPanTiltConfig(serial=serial(port), ids=ids, **settings))


async def started(*devices: Device) -> None:
    for d in devices:
        await d.start()
    for d in devices:
        await until(lambda d=d: d.state in (DeviceState.READY, DeviceState.FAULTED), 15.0)


def goal_writes(emu_packets: list[bytes]) -> list[bytes]:
    """Packets that write goal_position (42), directly or by sync write."""
    return [p for p in emu_packets if p[4] in (0x03, 0x83) and p[5] == 42]
