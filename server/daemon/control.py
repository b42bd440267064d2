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
import dataclasses
import logging
import math
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np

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
from server.control.place import Grip, PlaceParams, place_plan
from server.control.placing import PlaceLoop, PlaceRecord
from server.control.target import TargetTrack
from server.daemon.config import ControlConfig
from server.daemon.supervisor import Supervisor
from server.daemon.watchdog import Watchdog
from server.devices import names
from server.devices.arm.base import ArmBase
from server.devices.camera.base import CameraBase
from server.devices.errors import LimitError, NotReady
from server.devices.events import DeviceState, StateEvent
from server.devices.ownership import GRASP, PLACE, VERGENCE, DeviceBusy, current_owner
from server.devices.ptu.base import PanTiltBase
from server.pipeline.estimator import Estimator
from server.pipeline.learner import ModelLearner

log = logging.getLogger("graspd.control")
KEEP_GRASPS = 50
MOTION_OK = (DeviceState.READY, DeviceState.MOVING)


class GraspBusy(Exception):
    """A grasp is already running."""


class PlaceBusy(GraspBusy):
    """A place or a release is running."""


class DemoBusy(GraspBusy):
    """The demo is running: it owns the grasps and places until it ends or is cancelled."""


class ObjectHeld(Exception):
    """A grasp was asked for with an object in the jaws."""


class NothingHeld(Exception):
    """A place was asked for with nothing in the jaws."""


Listener = Callable[[str, dict[str, Any]], None]
PlaceTarget = tuple[float, float, float] | Callable[[Grip], tuple[float, float, float] | None]
"""Where ``then: place`` sets the object down: a target, or one chosen from the grip."""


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
        self._grip: Grip | None = None
        self._places: OrderedDict[str, PlaceRecord] = OrderedDict()
        self._place_task: asyncio.Task[PlaceRecord] | None = None
        self._place_loop: PlaceLoop | None = None
        self._then: dict[str, str] = {}
        """A grasp's id -> the place that followed it (``then: place``)."""
        self.demo_task: asyncio.Task[Any] | None = None
        """The demo (``server.daemon.demo``), while it runs: it alone starts grasps and places."""
        self.demo: Any = None
        """The last demo's record (``demo.DemoRecord``)."""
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
        others = [d for d in sup.devices.values() if not isinstance(d, CameraBase)]
        return RigHandles(arm, ptus, self.watchdog.cameras(cameras), self.target, others)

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
        self,
        method: str | None = None,
        estimator: Estimator | None = None,
        *,
        then_place: PlaceTarget | None = None,
        demo: bool = False,
    ) -> GraspRecord:
        """Start a grasp; raises GraspBusy while one runs (or a place, or the demo),
        ObjectHeld with an object in the jaws, NotReady if the rig is not.

        ``estimator`` replaces the named method (the experiment harness's oracle);
        ``then_place``: where to set the object down once it is held (checked first)."""
        self._idle(demo)
        if self.running is not None:
            raise GraspBusy(f"grasp {self._current.id if self._current else '?'} is running")
        grip = self.grip
        if grip is not None:
            raise ObjectHeld(
                f"an object is held (grasp {grip.grasp_id}): place or release it first"
            )
        if isinstance(then_place, tuple):
            self.check_place(then_place)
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
        self._task = asyncio.create_task(
            self._run(loop, record, movers, then_place), name=f"grasp-{record.id}"
        )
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

    async def _run(
        self,
        loop: GraspLoop,
        record: GraspRecord,
        movers: list[str],
        then_place: PlaceTarget | None = None,
    ) -> GraspRecord:
        current_owner.set(GRASP)  # this task's moves are the grasp's
        try:
            with contextlib.suppress(asyncio.CancelledError):
                await loop.run(record)
            if record.outcome == Outcome.SUCCEEDED:
                self.target.clear()  # in the jaws now: the next grasp is chosen afresh
        finally:
            self.supervisor.owners.release(GRASP, movers)
            if record.outcome == Outcome.SUCCEEDED and loop.grip is not None:
                self._grip = dataclasses.replace(loop.grip, grasp_id=record.id)
        grip = self.grip
        if then_place is not None and grip is not None:
            target = then_place if isinstance(then_place, tuple) else then_place(grip)
            try:
                if target is None:
                    raise LimitError("no free spot in reach near where it was taken")
                place = self.start_place(target, demo=True)
                self._then[record.id] = place.id
            except Exception as e:  # the rig changed meanwhile: the grasp stands, no place
                log.warning("grasp=%s event=then_place_refused error=%s", record.id, e)
        return record

    def then(self, grasp_id: str) -> str | None:
        """The place that followed this grasp (``then: place``), if any."""
        return self._then.get(grasp_id)

    # -- held, place, release ----------------------------------------------------------------

    @property
    def grip(self) -> Grip | None:
        """The object held, as the controller knows it (``server.control.place``): its last
        grasp succeeded, and the jaws have not been told to open since (by any command:
        the arm reports the commanded opening, which closing leaves at 0)."""
        if self._grip is not None:
            arm = self.supervisor.devices.get(names.ARM)
            if not isinstance(arm, ArmBase) or arm.jaw_mm != 0.0:
                self._grip = None
        return self._grip

    @property
    def placing(self) -> PlaceRecord | None:
        task, loop = self._place_task, self._place_loop
        return loop.record if task is not None and not task.done() and loop is not None else None

    def place_state(self) -> dict[str, Any]:
        """The state's part of it: what is held, the place and the demo running."""
        grip, placing, demo = self.grip, self.placing, self.demo_task
        return {
            "held": grip.as_dict() if grip is not None else None,
            "place": placing.id if placing is not None else None,
            "demo": self.demo.id if demo is not None and not demo.done() else None,
        }

    def place(self, place_id: str) -> PlaceRecord | None:
        return self._places.get(place_id)

    def place_params(self) -> PlaceParams:
        return PlaceParams(grasp=self.params())

    def check_place(self, target: tuple[float, float, float]) -> None:
        """Refuse (LimitError) a target the arm cannot put an object on: every pose of the
        plan (with the present grip, or a nominal one) inside the arm's workspace."""
        if not all(math.isfinite(v) for v in target):
            raise LimitError("the place target must be finite")
        if target[2] < 0.0:
            raise LimitError(f"z {target[2]:.1f} mm is below the table (z 0)")
        arm = self.supervisor.device(names.ARM, ArmBase)
        pose = arm.pose()
        here = np.array([pose["x_mm"] or 0.0, pose["y_mm"] or 0.0, pose["z_mm"] or 0.0])
        plan = place_plan(np.array(target, float), here, self.grip, self.place_params())
        poses = (("over", plan.over), ("down", plan.down), ("up", plan.retreat),
                 ("back", plan.behind), ("back", plan.back))  # fmt: skip
        for what, xyz in poses:
            ok, why = arm.reachable(*(float(v) for v in xyz))
            if not ok:
                raise LimitError(f"the place target cannot be reached ({what}: {why})")

    def start_place(
        self, target: tuple[float, float, float] | None, *, demo: bool = False
    ) -> PlaceRecord:
        """Set the held object down with its base at ``target`` (x, y, z mm), or, without
        one, release it where it is. Raises NothingHeld (place only), GraspBusy, PlaceBusy,
        LimitError (nothing moves), NotReady."""
        self._idle(demo)
        running = self.running
        if running is not None and asyncio.current_task() is not self._task:  # then: place
            raise GraspBusy(f"grasp {running.id} is running: cancel it first")
        if self.placing is not None:
            raise PlaceBusy(f"{self.placing.kind} {self.placing.id} is running")
        grip = self.grip
        if target is not None:
            if grip is None:
                raise NothingHeld("nothing is held: grasp an object first")
            self.check_place(target)
        self.require_ready()
        try:
            self.supervisor.owners.acquire(PLACE, [names.ARM])
        except DeviceBusy as e:
            raise DeviceBusy(f"operator commands are in flight ({e}): wait for them") from e
        record = PlaceRecord(
            kind="release" if target is None else "place",
            target_mm=None if target is None else [float(v) for v in target],
        )
        self._places[record.id] = record
        while len(self._places) > KEEP_GRASPS:
            self._places.popitem(last=False)
        loop = PlaceLoop(self.handles(), record, self.place_params(), self.vergence)
        self._place_loop = loop
        self._place_task = asyncio.create_task(
            self._run_place(loop, grip), name=f"{record.kind}-{record.id}"
        )
        return record

    async def _run_place(self, loop: PlaceLoop, grip: Grip | None) -> PlaceRecord:
        current_owner.set(PLACE)
        try:
            with contextlib.suppress(asyncio.CancelledError):
                await loop.run(grip)
        finally:
            self.supervisor.owners.release(PLACE, [names.ARM])
            # The grip ends when the open was written (the arm's commanded opening, which
            # ``grip`` reads), not when the place meant to open: a cancel may drop it first.
            # Where the gripper was last seen was near where the object was: going back
            # there would sweep the jaws over the spot it was just set down on.
            self.search_memory.forget()
        return loop.record

    async def wait_place(self, place_id: str | None = None) -> PlaceRecord | None:
        task = self._place_task
        if task is not None:
            with contextlib.suppress(asyncio.CancelledError):
                await asyncio.shield(task)
        if place_id is not None:
            return self._places.get(place_id)
        return self._place_loop.record if self._place_loop is not None else None

    def _idle(self, demo: bool) -> None:
        if not demo and self.demo_task is not None and not self.demo_task.done():
            raise DemoBusy("the demo is running: cancel it first")

    async def wait(self, grasp_id: str | None = None) -> GraspRecord | None:
        task = self._task
        if task is not None:
            with contextlib.suppress(asyncio.CancelledError):
                await asyncio.shield(task)
        return self._grasps.get(grasp_id) if grasp_id else self._current

    async def cancel(self, reason: str | None = None) -> bool:
        """Cancel the demo, the running grasp and the running place; False if none ran.
        ``reason``: a fault or an e-stop (the outcome says faulted; the supervisor has
        halted and latched the devices). Without one it is the operator's cancel: the
        devices are stopped where they are, their halt cleared, and left ready."""
        # What runs is judged now, before anything awaits: an e-stop's fault events cancel
        # the tasks meanwhile (``_on_event``), and they count as cancelled here all the same.
        ran = [t is not None and not t.done() for t in (self.demo_task, self._task,
                                                        self._place_task)]  # fmt: skip
        demo = self.demo_task
        if demo is not None and ran[0]:
            demo.cancel()  # first, so that it starts nothing more
        await asyncio.gather(self._cancel_grasp(reason), self._cancel_place(reason))
        if demo is not None and ran[0]:
            with contextlib.suppress(asyncio.CancelledError):
                await demo
        return any(ran)

    async def _cancel_place(self, reason: str | None) -> bool:
        task, loop = self._place_task, self._place_loop
        if task is None or task.done() or loop is None:
            return False
        loop.fault_reason = reason
        loop.cancel_requested = True
        arm = self.supervisor.devices.get(names.ARM)
        if arm is not None:
            if reason is None:
                await arm.halt()
            await arm.quiesce()
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        if arm is not None and reason is None:
            await arm.recover()
        return True

    async def _cancel_grasp(self, reason: str | None) -> bool:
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
        if self._place_loop is not None and self._place_task is not None:
            self._place_loop.fault_reason = reason
            self._place_task.cancel()

    def _on_event(self, event: StateEvent) -> None:
        if event.state == DeviceState.FAULTED and (self.running or self.placing) is not None:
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
