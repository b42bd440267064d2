"""The one place that builds the rig from the config: each ``[devices.<name>]`` by its type,
the two cameras, and, when ``[rig] simulated``, the simulated rig they talk to.

It sits above both the daemon and the simulator, so that neither imports the other: the
``Supervisor`` is handed ``rig_factory()`` and calls it at start.
"""

from __future__ import annotations

import shutil
import tempfile
from functools import partial
from pathlib import Path

from server.daemon.config import CAMERA_SIDES, DaemonConfig, camera_name, on_ports
from server.daemon.supervisor import BuiltRig, RigFactory
from server.devices.base import Device
from server.devices.camera.inprocess import InProcessCamera
from server.devices.events import EventBus
from server.devices.registry import device_type
from server.sim.rig import SimRig


def drivers(config: DaemonConfig, bus: EventBus) -> list[Device]:
    """Every configured device's driver, by its type, in the config's order."""
    return [device_type(cfg.type).driver(name, cfg, bus) for name, cfg in config.devices.items()]


def cameras(config: DaemonConfig, bus: EventBus) -> list[Device]:
    """Both cameras' drivers, by their types (real hardware, or ``graspd sim``'s streams)."""
    out = []
    for side in CAMERA_SIDES:
        cfg = getattr(config.cameras, side)
        out.append(device_type(cfg.type, ("camera",)).driver(camera_name(side), cfg, bus))
    return out


def rig_factory(rig: SimRig | None = None) -> RigFactory:
    """Builds the configured rig; ``rig``: the simulated rig to run when the config says
    simulated (the experiment harness prepares each trial's), else one made from the config."""

    async def build(config: DaemonConfig, bus: EventBus) -> BuiltRig:
        if not config.rig.simulated:
            return BuiltRig([*drivers(config, bus), *cameras(config, bus)])
        return await _simulated(config, bus, rig)

    return build


async def _simulated(config: DaemonConfig, bus: EventBus, given: SimRig | None) -> BuiltRig:
    sim = given or SimRig(
        seed=config.rig.seed,
        time_scale=config.rig.time_scale,
        render_process=config.rig.render_process,
    )
    missing = [n for n in config.serial_configs() if n not in sim.emulators]
    if missing:
        raise ValueError(
            f"the simulated rig has no device {', '.join(missing)} "
            f"(it has {', '.join(sim.emulators)}); set [rig] simulated = false"
        )
    workdir = Path(tempfile.mkdtemp(prefix="graspd-rig-"))

    async def close() -> None:
        try:
            await sim.close()
        finally:
            shutil.rmtree(workdir, ignore_errors=True)

    try:
        ports = await sim.start(workdir)
        on_pty = on_ports(config, ports)
        # The simulated rig renders every camera in-process, whatever its type (as its ptys
        # stand in for every serial port).
        rendered = [
            InProcessCamera(
                camera_name(s), getattr(config.cameras, s), bus, partial(sim.camera_frame, s)
            )
            for s in CAMERA_SIDES
        ]
        return BuiltRig([*drivers(on_pty, bus), *rendered], simulation=sim, close=close)
    except BaseException:
        await close()
        raise
