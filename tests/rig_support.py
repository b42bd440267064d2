"""The embedded simulated rig under the daemon's own supervisor and control, for tests."""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator

from conftest import wait_ready

from server.composition import rig_factory
from server.daemon.config import DaemonConfig
from server.daemon.control import ControlService
from server.daemon.supervisor import Supervisor


def fast_config() -> DaemonConfig:
    """The default config with device motion instantaneous: the code's own pace."""
    cfg = DaemonConfig()
    cfg.rig.time_scale = 0.0
    return cfg


@contextlib.asynccontextmanager
async def embedded_daemon(
    cfg: DaemonConfig | None = None,
) -> AsyncIterator[tuple[Supervisor, ControlService]]:
    """Supervisor and ControlService on the embedded rig, every device ready; closed after."""
    sup = Supervisor(cfg or fast_config(), build=rig_factory())
    ctl = ControlService(sup)
    ctl.install()
    await sup.start()
    try:
        await wait_ready(sup)
        yield sup, ctl
    finally:
        await ctl.close()
        await sup.close()
