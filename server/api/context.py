"""What a handler is given: the daemon's services and who is asking, over which transport."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

from aiohttp import web

from server.api.errors import not_found
from server.api.redact import redact
from server.devices.errors import NotReady

if TYPE_CHECKING:
    from server.api.auth import Auth
    from server.api.registry import Registry
    from server.api.settings import ApiSettings
    from server.api.streams import CameraStreams
    from server.api.telemetry import Telemetry
    from server.daemon.control import ControlService
    from server.daemon.jog import Operator
    from server.daemon.supervisor import Supervisor
    from server.sim.rig import SimRig


def rig_state(
    supervisor: Supervisor, control: ControlService, operator: Operator
) -> dict[str, Any]:
    """The supervisor's snapshot with the control component's part."""
    snap = supervisor.snapshot()
    running = control.running
    grasps = control.grasps()
    try:
        vergence: bool | None = control.vergence.enabled
    except NotReady:
        vergence = None  # no rig to verge with (yet)
    snap["control"] = {
        "vergence": vergence,
        "grasp": running.id if running is not None else None,
        "last_grasp": grasps[-1].id if grasps else None,
        **control.place_state(),
        **operator.status(),
    }
    return snap


@dataclass
class ApiState:
    supervisor: Supervisor
    control: ControlService
    operator: Operator
    settings: ApiSettings
    auth: Auth
    registry: Registry
    telemetry: Telemetry
    streams: CameraStreams

    def state(self) -> dict[str, Any]:
        """The state as clients see it: URL credentials and secrets redacted."""
        state: dict[str, Any] = redact(rig_state(self.supervisor, self.control, self.operator))
        return state

    def rig(self) -> SimRig:
        """The embedded simulated rig; 404 ``not_simulated`` on real hardware."""
        rig = self.supervisor.rig
        if rig is None:
            raise not_found("not_simulated", "this daemon does not run the simulated rig")
        return rig


API_STATE = web.AppKey("api_state", ApiState)


@dataclass
class Context:
    api: ApiState
    transport: Literal["rest", "jsonrpc"]
    authed: bool
    """The caller showed the token (or a ticket, or no token is configured)."""
    client: Any = None
    """The websocket client (JSON-RPC only): what ``subscribe`` acts on."""
    after_reply: list[Callable[[], None]] = field(default_factory=list)
    """Run once the reply is queued (JSON-RPC): a subscription's snapshot follows its reply."""
