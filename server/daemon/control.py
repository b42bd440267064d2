"""The control component: the vergence loop always on, grasps on demand.

It builds the loops of ``server.control.loops`` on the supervisor's devices, so the daemon
grasps through the very same drivers and controllers as the experiment harness. A device
fault (or an emergency stop) during a grasp cancels it with the outcome ``faulted``.

Ownership: a grasp takes every moving device for its whole run (``MotionOwners``), so an
operator jog during it is refused (409), and a grasp asked for while jogs are in flight is
refused too; the vergence loop moves the heads in its own (weak) name and yields them to
either. A cancel stops the grasp's devices and leaves them ready, never faulted.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

from server.control.events import GraspStarted
from server.control.grasp import GraspParams, Outcome
from server.control.loops import (
    ALL_METHODS,
    GraspLoop,
    GraspRecord,
    RigHandles,
    SearchMemory,
    VergenceLoop,
)
from server.control.target import TargetTrack
from server.daemon.config import ControlConfig
from server.daemon.supervisor import Supervisor
from server.daemon.watchdog import Watchdog
from server.devices import names
from server.devices.arm.base import ArmBase
from server.devices.camera.base import CameraBase
from server.devices.errors import NotReady
from server.devices.events import DeviceState, StateEvent
from server.devices.ownership import GRASP, VERGENCE, DeviceBusy, current_owner
from server.devices.ptu.base import PanTiltBase
from server.pipeline.estimator import Estimator
from server.pipeline.learner import ModelLearner

log = logging.getLogger("graspd.control")
KEEP_GRASPS = 50
MOTION_OK = (DeviceState.READY, DeviceState.MOVING)


class GraspBusy(Exception):
    """A grasp is already running."""


Listener = Callable[[str, dict[str, Any]], None]


class ControlService:
    def __init__(self, supervisor: Supervisor, config: ControlConfig | None = None) -> None:
        self.supervisor = supervisor
        self.config = config or supervisor.config.control
        self._vergence: VergenceLoop | None = None
        self._grasps: OrderedDict[str, GraspRecord] = OrderedDict()
        self._task: asyncio.Task[GraspRecord] | None = None
        self._current: GraspRecord | None = None
        self._loop: GraspLoop | None = None
        self._listeners: list[Listener] = []
        self._unsubscribe: Callable[[], None] | None = None
        self.search_memory = SearchMemory()
        """Where the gripper was last seen, for the next grasp's search (one per session)."""
        self.target = TargetTrack()
        """The operator's chosen object (empty: the default rule's), kept by every loop."""
        self.model = ModelLearner()
        """What adaptive learnt of the model's errors, the next grasp's warm start (one per
        session: dropped when the stand's encoders say the cameras moved; a head bumped
        shows in the cameras, as moves the learnt model misses, and the learner drops it)."""
        self._stand_at: dict[str, Any] | None = None
        self._fault_hold = False
        """Vergence is held while a device is faulted: the supervisor's halt-all must last."""
        self.watchdog = Watchdog(supervisor, self._watched, self.config.watchdog_stall_s)

    # -- lifecycle ---------------------------------------------------------------------------

    def install(self) -> None:
        """Register the vergence loop with the supervisor (before it starts)."""
        self.supervisor.add_task("vergence", self._run_vergence)
        self.supervisor.add_task("watchdog", self.watchdog.run)
        self._unsubscribe = self.supervisor.bus.subscribe(self._on_event)

    async def close(self) -> None:
        await self.cancel()
        if self._unsubscribe is not None:
            self._unsubscribe()
            self._unsubscribe = None

    def subscribe(self, listener: Listener) -> Callable[[], None]:
        self._listeners.append(listener)
        return lambda: self._listeners.remove(listener)

    def _emit(self, kind: str, data: dict[str, Any]) -> None:
        for listener in list(self._listeners):
            try:
                listener(kind, data)
            except Exception:
                log.exception("control listener failed")

    # -- the rig -----------------------------------------------------------------------------

    def handles(self) -> RigHandles:
        sup = self.supervisor
        arm = sup.device(names.ARM, ArmBase)
        ptus = {s: sup.device(names.ptu(s), PanTiltBase) for s in names.SIDES}
        cameras = {s: sup.device(names.camera(s), CameraBase) for s in names.SIDES}
        # The cameras beat the watchdog on each look.
        return RigHandles(arm, ptus, self.watchdog.cameras(cameras), self.target)

    def _watched(self) -> str | None:
        """The loop that moves devices now, for the watchdog."""
        if self.running is not None:
            return "grasp"
        return "vergence" if self._vergence is not None and self._vergence.enabled else None

    @property
    def vergence(self) -> VergenceLoop:
        if self._vergence is None:
            self._vergence = VergenceLoop(self.handles())
            self._vergence.enabled = self.config.vergence_at_start
        return self._vergence

    def require_ready(self) -> None:
        self.supervisor.require_clear()
        bad = [
            f"{name} is {dev.state.value}"
            for name, dev in self.supervisor.devices.items()
            if dev.state not in MOTION_OK or dev.fault is not None
        ]
        if bad:
            raise NotReady("devices not ready: " + ", ".join(bad))

    async def _run_vergence(self) -> None:
        current_owner.set(VERGENCE)  # this task's moves, in the loop's own (weak) name
        while not self.supervisor.devices:
            await asyncio.sleep(0.1)
        await self.vergence.run()

    def set_vergence(self, on: bool) -> None:
        self.vergence.enabled = on

    async def choose_target(self, side: str, uv: tuple[float, float]) -> dict[str, Any]:
        """The operator clicked ``uv`` in ``side``'s image: that object is the one to grasp
        (raises NoCandidate; GraspBusy while a grasp runs)."""
        if self.running is not None:
            raise GraspBusy("a grasp is running: choose before it starts")
        self.supervisor.require_clear()
        return {"target": await self.vergence.choose(side, uv)}

    def clear_target(self) -> dict[str, Any]:
        self.target.clear()
        return {"target": self.target.as_dict()}

    # -- grasps ------------------------------------------------------------------------------

    @property
    def running(self) -> GraspRecord | None:
        return self._current if self._task is not None and not self._task.done() else None

    def grasp(self, grasp_id: str) -> GraspRecord | None:
        return self._grasps.get(grasp_id)

    def grasps(self) -> list[GraspRecord]:
        return list(self._grasps.values())

    def params(self) -> GraspParams:
        c = self.config
        return GraspParams(
            gains=(c.k_x, c.k_y, c.k_z),
            d_x_mm=c.d_x_mm,
            tolerance_mm=c.tolerance_mm,
            max_repetitions=c.max_repetitions,
        )

    def start_grasp(
        self, method: str | None = None, estimator: Estimator | None = None
    ) -> GraspRecord:
        """Start a grasp; raises GraspBusy while one runs, NotReady if the rig is not.

        ``estimator`` replaces the named method (the experiment harness's oracle)."""
        if self.running is not None:
            raise GraspBusy(f"grasp {self._current.id if self._current else '?'} is running")
        method = estimator.method if estimator is not None else method or self.config.grasp_method
        if estimator is None and method not in ALL_METHODS:
            raise ValueError(f"method must be one of {', '.join(ALL_METHODS)}")
        self.require_ready()
        movers = [d.name for d in self.supervisor.movers]
        try:
            self.supervisor.owners.acquire(GRASP, movers)
        except DeviceBusy as e:
            raise DeviceBusy(f"operator commands are in flight ({e}): wait for them") from e
        try:
            loop = self._new_loop(method, estimator)
        except BaseException:
            self.supervisor.owners.release(GRASP, movers)
            raise
        record = GraspRecord()
        self._grasps[record.id] = record
        while len(self._grasps) > KEEP_GRASPS:
            self._grasps.popitem(last=False)
        self._current, self._loop = record, loop
        self._task = asyncio.create_task(self._run(loop, record, movers), name=f"grasp-{record.id}")
        started = GraspStarted(record.id, record.started, method)
        self._emit(started.KIND, started.data())
        log.debug("grasp=%s event=started method=%s", record.id, method)
        return record

    def _new_loop(self, method: str, estimator: Estimator | None) -> GraspLoop:
        stand = self.supervisor.devices.get("stand")
        at = stand.position() if stand is not None else None
        if at != self._stand_at:  # the cameras moved: where the gripper was seen is moot,
            self.search_memory.forget()  # and so is what the moves taught of the view
            self.model.forget()
            self._stand_at = at
        else:
            self.model.carry_over()
        return GraspLoop(
            self.handles(), self.vergence, self.params(), method,
            listener=self._emit, estimator=estimator, memory=self.search_memory,
            learner=self.model,
        )  # fmt: skip

    async def _run(self, loop: GraspLoop, record: GraspRecord, movers: list[str]) -> GraspRecord:
        current_owner.set(GRASP)  # this task's moves are the grasp's
        try:
            with contextlib.suppress(asyncio.CancelledError):
                await loop.run(record)
            if record.outcome == Outcome.SUCCEEDED:
                self.target.clear()  # in the jaws now: the next grasp is chosen afresh
        finally:
            self.supervisor.owners.release(GRASP, movers)
        return record

    async def wait(self, grasp_id: str | None = None) -> GraspRecord | None:
        task = self._task
        if task is not None:
            with contextlib.suppress(asyncio.CancelledError):
                await asyncio.shield(task)
        return self._grasps.get(grasp_id) if grasp_id else self._current

    async def cancel(self, reason: str | None = None) -> bool:
        """Cancel the running grasp; False if none. ``reason``: a fault or an e-stop (the
        outcome says faulted; the supervisor has halted and latched the devices). Without
        one it is the operator's cancel: the grasp's devices are stopped where they are,
        their halt cleared, and left ready."""
        task, loop = self._task, self._loop
        if task is None or task.done() or loop is None:
            return False
        loop.fault_reason = reason
        loop.cancel_requested = True
        devices = [self.supervisor.devices[n] for n in ("arm", "ptu_left", "ptu_right")
                   if n in self.supervisor.devices]  # fmt: skip
        if reason is None:
            await asyncio.gather(*(d.halt() for d in devices))
        # The command in flight ends (cut short) before the task is cancelled, so that no
        # reply is left unread on a line; what the task sends next is dropped at the gate.
        await asyncio.gather(*(d.quiesce() for d in devices))
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        if reason is None:
            await asyncio.gather(*(d.recover() for d in devices))
        return True

    def _cancel(self, reason: str | None) -> None:
        if self._loop is not None:
            self._loop.fault_reason = reason
        if self._task is not None:
            self._task.cancel()

    def _on_event(self, event: StateEvent) -> None:
        if event.state == DeviceState.FAULTED and self.running is not None:
            self._cancel(f"{event.device} faulted: {event.fault}")
        # A fault halts every device; vergence must not start the heads again until every
        # fault is reset (an e-stop holds it already, through the operator).
        faulted = any(d.fault is not None for d in self.supervisor.devices.values())
        if faulted and not self._fault_hold and not self.supervisor.estopped:
            with contextlib.suppress(NotReady):
                self.vergence.hold()
                self._fault_hold = True
        elif not faulted and self._fault_hold:
            self._fault_hold = False
            self.vergence.release()
