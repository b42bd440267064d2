"""The 3-D view: a viser server on its own port, fed by the daemon.

Drawn (see ``layers``): the robot frame and the table; from the controller's data only, the
gripper as the arm reports it and, for the current grasp, the approach path repetition by
repetition (``arm_mm`` is the gripper P, ``arm_mm + estimate_mm`` the estimated object O);
and, on the simulated rig only, the truth from ``supervisor.rig.truth()`` as a translucent
layer. The controller does not know where the cameras or the stand are, so they are drawn in
the truth layer only: with real hardware no camera is drawn at all.

Viewers only look. Each gets a 'Show truth' checkbox of its own that hides the truth layer
in that viewer alone (a client-side visibility of ``/truth``): viser lets a client set any
attribute of a GUI handle it is shown, so no handle a client sees is shared with another
viewer or leads to the daemon's state. The view has no token: it binds where the API does
unless configured otherwise (``graspd serve`` refuses a different address beyond loopback
without a strong token).

Threads: viser serves from its own thread. The daemon's loop keeps the state (fed by the
control events) and at most ``max_rate_hz`` times a second, when something changed, builds
the node table and hands it to a worker thread that sends what changed to viser; while one
table is being sent, newer changes wait and coalesce into the next. Viser's GUI callbacks
run in viser's threads and are handed to the loop with ``call_soon_threadsafe``.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
from collections.abc import Callable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Any

import viser

from server.daemon.control import ControlService
from server.daemon.supervisor import Supervisor
from server.devices import names
from server.devices.arm.base import ArmBase
from server.devices.camera.base import CameraBase
from server.devices.camera.frame import CCIR_SIZE
from server.viz.layers import TRUTH, controller_layer, static_layer, truth_layer
from server.viz.nodes import Node
from server.viz.views import (
    ArmView,
    GraspView,
    Repetition,
    TruthSample,
    TruthView,
    arm_view,
    seen_object,
    truth_sample,
    truth_view,
)
from server.viz.writer import SceneWriter

log = logging.getLogger("graspd.viz")


@dataclasses.dataclass(frozen=True)
class TruthToggle:
    box: Any
    """The viewer's checkbox (a viser GuiCheckboxHandle of that client)."""
    layer: Any
    """The viewer's own ``/truth`` frame, whose visibility hides the layer there."""


DEFAULT_IMAGE_SIZE = CCIR_SIZE
"""CCIR frames, until a camera has delivered one."""
LOOPBACK = ("127.0.0.1", "localhost", "::1")
LEGEND = """\
**Controller** (what it knows): orange, the gripper P at each look (the arm's report);
magenta, the estimated object O = P + estimate; yellow, the estimated reference point;
small axes, the gripper as the arm reports it now.

**Truth** (simulator only, translucent): green, the true gripper; cyan, the true object;
blue and red, the left and right cameras with their object planes Π; grey, the stand.
"""


class VizService:
    def __init__(
        self,
        supervisor: Supervisor,
        control: ControlService,
        host: str = "127.0.0.1",
        port: int = 8081,
        *,
        max_rate_hz: float = 10.0,
    ) -> None:
        """Start it after the supervisor: the truth layer and its checkbox exist only if the
        supervisor has a simulated rig by then. ``port`` 0: any free port (see ``port``)."""
        if max_rate_hz <= 0:
            raise ValueError("max_rate_hz must be positive")
        self.supervisor = supervisor
        self.control = control
        self.host = host
        self.requested_port = port
        self.port: int | None = None
        """The port bound (viser moves on to the next free one if the requested is taken)."""
        self.max_rate_hz = max_rate_hz
        self.show_truth = True
        """Whether the truth layer is sent at all (the daemon's choice; no viewer's)."""
        self.toggles: dict[int, TruthToggle] = {}
        """Each connected viewer's own truth checkbox, by viser client id."""
        self._grasp = GraspView()
        self._truth_path: list[TruthSample] = []
        self._dirty = True
        self._polled: tuple[ArmView | None, TruthView | None] | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._io: ThreadPoolExecutor | None = None
        self._server: viser.ViserServer | None = None
        self._writer: SceneWriter | None = None
        self._pending: Future[None] | None = None
        self._task: asyncio.Task[None] | None = None
        self._unsubscribe: Callable[[], None] | None = None

    # -- lifecycle -----------------------------------------------------------------------------

    async def start(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._io = ThreadPoolExecutor(1, thread_name_prefix="viz")
        with_truth = self.supervisor.rig is not None
        try:
            self._server = await self._loop.run_in_executor(self._io, self._make_server, with_truth)
        except BaseException:
            self._io.shutdown(wait=False)
            self._io = None
            raise
        self.port = self._server.get_port()
        if self.requested_port not in (0, self.port):
            log.warning(
                "event=viz_port_taken requested=%d bound=%d", self.requested_port, self.port
            )
        self._writer = SceneWriter(self._server.scene)
        self._unsubscribe = self.control.subscribe(self._on_control)
        self._task = asyncio.create_task(self._run(), name="viz-flush")
        log.info("event=viz_listening url=http://%s:%s truth=%s", self.host, self.port, with_truth)
        if self.host not in LOOPBACK:
            log.warning("event=viz_exposed host=%s detail=%s", self.host, "no token on the view")

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
            self._task = None
        if self._unsubscribe is not None:
            self._unsubscribe()
            self._unsubscribe = None
        io, server = self._io, self._server
        self._io = self._server = None
        if io is not None:
            if server is not None:
                # Queued behind any table still being sent; stop() joins viser's threads.
                await asyncio.get_running_loop().run_in_executor(io, server.stop)
            io.shutdown(wait=False)
        log.info("event=viz_closed")

    def _make_server(self, with_truth: bool) -> viser.ViserServer:
        server = viser.ViserServer(
            host=self.host, port=self.requested_port, label="graspd", verbose=False
        )
        server.initial_camera.position = (1.3, -1.0, 1.0)
        server.initial_camera.look_at = (0.35, 0.0, 0.1)
        server.gui.add_markdown(LEGEND)
        if with_truth:
            server.on_client_connect(self._add_truth_toggle)
            server.on_client_disconnect(self._drop_truth_toggle)
        return server

    def _drop_truth_toggle(self, client: viser.ClientHandle) -> None:
        self.toggles.pop(client.client_id, None)

    def _add_truth_toggle(self, client: viser.ClientHandle) -> None:
        """Runs in viser's threads, once per viewer: its own checkbox over its own view of
        the truth layer (the layer's nodes are the server's, shared; their parent's
        visibility is set in this client only)."""
        layer = client.scene.add_frame(TRUTH, show_axes=False)
        box = client.gui.add_checkbox(
            "Show truth", True, hint="The simulator's true poses (translucent), in this view"
        )

        def toggled(_: Any) -> None:
            layer.visible = bool(box.value)

        box.on_update(toggled)
        self.toggles[client.client_id] = TruthToggle(box, layer)

    # -- state (event loop only) ------------------------------------------------------------------

    @property
    def nodes(self) -> Mapping[str, Node]:
        """The nodes as last sent to viser, by name."""
        return {} if self._writer is None else self._writer.applied

    @property
    def grasp(self) -> GraspView:
        return self._grasp

    def set_show_truth(self, on: bool) -> None:
        self.show_truth = on
        self._dirty = True

    def set_show_truth_threadsafe(self, on: bool) -> None:
        """``set_show_truth`` from any thread: handed to the daemon's loop."""
        if self._loop is not None:
            self._loop.call_soon_threadsafe(self.set_show_truth, on)

    def _on_control(self, kind: str, data: dict[str, Any]) -> None:
        g = self._grasp
        if kind == "grasp_started":
            self._grasp = GraspView(str(data["id"]))
            self._truth_path = []
        elif kind == "grasp_repetition":
            rep = Repetition.from_event(data)
            self._grasp = dataclasses.replace(
                g, grasp_id=str(data["id"]), repetitions=(*g.repetitions, rep)
            )
            rig = self.supervisor.rig
            if rig is not None:
                self._truth_path.append(truth_sample(rig.truth()))
        elif kind == "grasp_outcome":
            self._grasp = dataclasses.replace(g, outcome=data.get("outcome"))
        else:
            return
        self._dirty = True

    # -- flushing ---------------------------------------------------------------------------------

    async def _run(self) -> None:
        period = 1.0 / self.max_rate_hz
        while True:
            try:
                self._flush()
            except Exception:
                log.exception("event=viz_flush_failed")
            await asyncio.sleep(period)

    def _flush(self) -> None:
        if self._pending is not None and not self._pending.done():
            return  # still sending: whatever changed meanwhile goes in the next table
        polled = (self._arm(), self._truth())
        if not self._dirty and polled == self._polled:
            return
        self._dirty, self._polled = False, polled
        nodes = self.scene_nodes(*polled)
        assert self._io is not None and self._writer is not None
        self._pending = self._io.submit(self._writer.apply, nodes)
        self._pending.add_done_callback(_log_failure)

    def scene_nodes(self, arm: ArmView | None, truth: TruthView | None) -> dict[str, Node]:
        nodes = static_layer()
        nodes.update(controller_layer(self._grasp, arm))
        if truth is not None:
            nodes.update(truth_layer(truth))
        return nodes

    def _arm(self) -> ArmView | None:
        arm = self.supervisor.find(names.ARM, ArmBase)
        return arm_view(arm.pose()) if arm is not None else None

    def _truth(self) -> TruthView | None:
        rig = self.supervisor.rig
        if rig is None or not self.show_truth:
            return None
        truth = rig.truth()
        chosen = seen_object(truth, "left", self.control.target.as_dict()["left"])
        return truth_view(truth, self._image_size(), tuple(self._truth_path), chosen)

    def _image_size(self) -> tuple[int, int]:
        cam = self.supervisor.find(names.camera("left"), CameraBase)
        frame = cam.latest() if cam is not None else None
        return DEFAULT_IMAGE_SIZE if frame is None else (frame.width, frame.height)


def _log_failure(future: Future[None]) -> None:
    if not future.cancelled() and future.exception() is not None:
        log.error("event=viz_send_failed error=%r", future.exception())
