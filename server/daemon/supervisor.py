"""The supervisor: owns the event bus, every device, the simulated rig and background tasks.

It does not build the rig: a ``RigFactory`` (``server.composition.rig_factory``) does, from
the config, and hands over the devices and, when simulated, the simulation they talk to.

Safety is decided here and enforced at each device's gate, where bytes are written
(``server.devices.base``): a device entering FAULTED drops what is queued for every device
and halts them all; an emergency stop latches every mover and halts it at once. Until
``reset``, the interlock refuses every motion command on every device at its gate. The
supervisor also keeps the register of who drives which device (``MotionOwners``).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from collections import deque
from collections.abc import Awaitable, Callable, Coroutine, Iterable
from dataclasses import dataclass
from typing import Any, TypeVar

from server.daemon.config import DaemonConfig
from server.devices.base import Device
from server.devices.errors import NotReady
from server.devices.events import DeviceState, EventBus, StateEvent
from server.devices.ownership import MotionOwners

D = TypeVar("D", bound=Device)

log = logging.getLogger("graspd.supervisor")

EVENT_LOG_SIZE = 500
TASK_BACKOFF_S = (0.5, 30.0)
"""First and longest wait before a crashed background task is restarted."""
TASK_HEALTHY_S = 60.0
"""A task that ran this long before crashing starts over from the shortest backoff."""

TaskFactory = Callable[[], Coroutine[Any, Any, None]]


class HomingUnderWay(NotReady):
    """Home asked for while devices are still homing (after a reset, or at start)."""


@dataclass
class BuiltRig:
    """What a ``RigFactory`` hands the supervisor."""

    devices: list[Device]
    simulation: Any = None
    """The simulated rig the devices talk to (None: real hardware): the API's ``sim.*``
    endpoints and the 3-D view's truth layer read it; the control loops never do."""
    close: Callable[[], Awaitable[None]] | None = None
    """Stops what the factory started besides the devices (the simulation, its folder)."""


RigFactory = Callable[[DaemonConfig, EventBus], Awaitable[BuiltRig]]


@dataclass
class _Task:
    name: str
    factory: TaskFactory
    task: asyncio.Task[None] | None = None
    state: str = "pending"
    """pending, running, backoff (crashed, waiting to restart), finished or cancelled."""
    restarts: int = 0
    last_error: str | None = None


class Supervisor:
    def __init__(
        self,
        config: DaemonConfig | None = None,
        *,
        devices: Iterable[Device] | None = None,
        bus: EventBus | None = None,
        build: RigFactory | None = None,
    ) -> None:
        """``build`` makes the rig at start (``server.composition.rig_factory()``);
        ``devices``: use these instead (tests), publishing on ``bus``. One of them is needed."""
        self.config = config or DaemonConfig()
        self.bus = bus or EventBus()
        self.devices: dict[str, Device] = {}
        self.rig: Any = None
        """The simulation the devices talk to (``BuiltRig.simulation``); None on hardware."""
        self._build = build
        self._close_rig: Callable[[], Awaitable[None]] | None = None
        self._given = list(devices) if devices is not None else None
        self._events: deque[StateEvent] = deque(maxlen=EVENT_LOG_SIZE)
        self._last_fault: dict[str, dict[str, Any]] = {}
        self._estop: dict[str, Any] | None = None
        self._estopping = False
        self._tasks: dict[str, _Task] = {}
        self._side_tasks: set[asyncio.Task[Any]] = set()
        self._unsubscribe: Callable[[], None] | None = None
        self._started = False
        self.owners = MotionOwners()
        """Who drives which device: a grasp, the vergence loop or the operator."""

    # -- lifecycle ------------------------------------------------------------------------------

    async def start(self) -> None:
        if self._started:
            return
        self._unsubscribe = self.bus.subscribe(self._on_event)
        try:
            if self._given is not None:
                devices = self._given
            elif self._build is not None:
                built = await self._build(self.config, self.bus)
                self.rig, self._close_rig = built.simulation, built.close
                devices = built.devices
            else:
                raise RuntimeError("a Supervisor needs devices or a rig factory to start")
            self.devices = {d.name: d for d in devices}
            for device in devices:
                device.interlock = self.interlock
                device.owners = self.owners
                await device.start()
        except BaseException:
            await self.close()
            raise
        self._started = True
        simulated = self.rig is not None
        log.info("event=started devices=%s simulated=%s", ",".join(self.devices), simulated)
        for spec in self._tasks.values():
            self._launch(spec)

    async def close(self) -> None:
        """Cancel the background tasks, halt and close every device, stop the rig."""
        self._started = False
        tasks = [t.task for t in self._tasks.values() if t.task is not None]
        for spec in self._tasks.values():
            if spec.task is not None:
                spec.task.cancel()
                spec.state = "cancelled"
        await asyncio.gather(*tasks, return_exceptions=True)
        for side in list(self._side_tasks):
            side.cancel()
        await asyncio.gather(*self._side_tasks, return_exceptions=True)
        # Device.close halts before closing its port; all at once, as for a stop.
        results = await asyncio.gather(
            *(d.close() for d in self.devices.values()), return_exceptions=True
        )
        for device, result in zip(self.devices.values(), results, strict=True):
            if isinstance(result, BaseException):
                log.error("device=%s event=close_failed error=%s", device.name, repr(result))
        close_rig, self._close_rig = self._close_rig, None
        self.rig = None
        if close_rig is not None:
            with contextlib.suppress(Exception):
                await close_rig()
        if self._unsubscribe is not None:
            self._unsubscribe()
            self._unsubscribe = None
        log.info("event=closed")

    # -- state ------------------------------------------------------------------------------------

    def find(self, name: str, contract: type[D]) -> D | None:
        """The device called ``name`` if the rig has one that keeps ``contract`` (``ArmBase``,
        ``CameraBase``, ...); the one lookup by name every caller uses."""
        device = self.devices.get(name)
        return device if isinstance(device, contract) else None

    def device(self, name: str, contract: type[D]) -> D:
        """``find``, or NotReady naming what is missing."""
        device = self.find(name, contract)
        if device is None:
            raise NotReady(f"the rig has no {contract.kind} named {name!r}")
        return device

    @property
    def estopped(self) -> bool:
        return self._estop is not None

    def interlock(self) -> str | None:
        """Why no device may move now, or None: checked at every motion command's gate."""
        if self._estop is not None:
            return f"emergency stop latched ({self._estop['reason']})"
        for device in self.devices.values():
            if device.fault is not None:
                return f"{device.name} is faulted (reset first)"
        return None

    @property
    def movers(self) -> list[Device]:
        return [d for d in self.devices.values() if d.kind != "camera"]

    def require_clear(self) -> None:
        """For the control loops: refuse to start motion while the e-stop is latched."""
        if self._estop is not None:
            raise NotReady(f"emergency stop latched ({self._estop['reason']}): reset first")

    def snapshot(self) -> dict[str, Any]:
        devices = {}
        for name, device in self.devices.items():
            snap = device.snapshot()
            snap["last_fault"] = self._last_fault.get(name)
            devices[name] = snap
        # Ready to be commanded: a unit that is moving (vergence keeps the heads busy) is.
        ready = bool(self.devices) and all(
            d.state in (DeviceState.READY, DeviceState.MOVING) and d.fault is None
            for d in self.devices.values()
        )
        return {
            "time": time.time(),
            "simulated": self.config.rig.simulated,
            "ready": ready and self._estop is None,
            "estop": {"latched": self._estop is not None, **(self._estop or {})},
            "owners": self.owners.snapshot(),
            "devices": devices,
            "tasks": {
                t.name: {"state": t.state, "restarts": t.restarts, "last_error": t.last_error}
                for t in self._tasks.values()
            },
        }

    def events(self, since: float | None = None) -> list[StateEvent]:
        """The event log, oldest first (the last ``EVENT_LOG_SIZE``); ``since``: Unix time."""
        if since is None:
            return list(self._events)
        return [e for e in self._events if e.time > since]

    def _on_event(self, event: StateEvent) -> None:
        self._events.append(event)
        if event.state != DeviceState.FAULTED:
            return
        self._last_fault[event.device] = {"message": event.fault, "time": event.time}
        if self._estopping or not self._started:
            return  # the stop halts everything already; on close there is nothing to save
        log.warning("event=halt_all cause=fault device=%s fault=%s", event.device, event.fault)
        others = [d for d in self.devices.values() if d.name != event.device]
        for device in others:
            device.interrupt()  # now, not when the halt task runs: queued commands drop
        self._spawn(self._halt(others))

    def _spawn(self, coro: Coroutine[Any, Any, Any]) -> None:
        task = asyncio.get_running_loop().create_task(coro)
        self._side_tasks.add(task)  # held, so that it is not collected half-way
        task.add_done_callback(self._side_tasks.discard)

    # -- commands -------------------------------------------------------------------------------

    async def halt_all(self) -> None:
        await self._halt(self.devices.values())

    async def _halt(self, devices: Iterable[Device]) -> None:
        devices = list(devices)
        results = await asyncio.gather(*(d.halt() for d in devices), return_exceptions=True)
        for device, result in zip(devices, results, strict=True):
            if isinstance(result, Exception):
                log.error("device=%s event=halt_failed error=%s", device.name, repr(result))

    async def emergency_stop(self, reason: str = "emergency stop") -> None:
        """Halt every device at once and latch them until ``reset``."""
        if self._estop is None:
            self._estop = {"reason": reason, "time": time.time()}
        log.error("event=emergency_stop reason=%s", reason)
        self._estopping = True
        try:
            # Latch first: from this instant no driver accepts a new motion command.
            for device in self.devices.values():
                if device.kind != "camera":  # cameras do not move, and the view stays useful
                    device.latch(f"emergency stop: {reason}")
        finally:
            self._estopping = False
        await self.halt_all()

    async def reset(self) -> None:
        """Clear the e-stop latch and every device's fault (devices re-home if they must)."""
        self._estop = None
        results = await asyncio.gather(
            *(d.reset() for d in self.devices.values()), return_exceptions=True
        )
        for device, result in zip(self.devices.values(), results, strict=True):
            if isinstance(result, Exception):
                log.error("device=%s event=reset_failed error=%s", device.name, repr(result))
        log.info("event=reset")

    async def home(self, timeout: float = 180.0) -> None:
        """Halt, then home every moving device again, all at once; returns when all are ready.

        Raises NotReady while the e-stop is latched or a device is faulted or disconnected.
        """
        self.require_clear()
        movers = self.movers
        for d in movers:
            if d.fault is not None or not d.connected:
                raise NotReady(f"{d.name} cannot home: {d.fault or 'not connected'}")
        homing = [d.name for d in movers if d.state == DeviceState.HOMING or not d.homed]
        if homing:
            # Halting a homing run would fault it (the arm's NT ends in ER 1): wait for it.
            raise HomingUnderWay(f"homing is under way ({', '.join(homing)}): wait for it")
        await self._halt(movers)
        for d in movers:
            # The device task re-runs its homing when it finds the device unhomed.
            d.homed = False
        log.info("event=home devices=%s", ",".join(d.name for d in movers))
        await asyncio.gather(*(_homed(d, timeout) for d in movers))

    # -- background tasks ---------------------------------------------------------------------

    def add_task(self, name: str, coro_factory: TaskFactory) -> None:
        """Run ``coro_factory()`` while the daemon runs; restarted with backoff if it crashes.

        Started with the daemon (at once if it already runs), cancelled on close. A task that
        returns is finished and not restarted.
        """
        old = self._tasks.get(name)
        if old is not None and old.task is not None and not old.task.done():
            raise ValueError(f"a task named {name!r} is already running")
        spec = _Task(name, coro_factory)
        self._tasks[name] = spec
        if self._started:
            self._launch(spec)

    async def cancel_task(self, name: str) -> None:
        spec = self._tasks.pop(name, None)
        if spec is not None and spec.task is not None:
            spec.task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await spec.task

    def _launch(self, spec: _Task) -> None:
        spec.task = asyncio.create_task(self._keep_running(spec), name=f"task-{spec.name}")

    async def _keep_running(self, spec: _Task) -> None:
        backoff, longest = TASK_BACKOFF_S
        while True:
            started = time.monotonic()
            spec.state = "running"
            try:
                await spec.factory()
            except asyncio.CancelledError:
                spec.state = "cancelled"
                raise
            except Exception as e:
                if time.monotonic() - started > TASK_HEALTHY_S:
                    backoff = TASK_BACKOFF_S[0]
                spec.restarts += 1
                spec.last_error = f"{type(e).__name__}: {e}"
                spec.state = "backoff"
                log.exception(
                    "task=%s event=crashed restart_in_s=%.1f error=%s",
                    spec.name,
                    backoff,
                    spec.last_error,
                )
                await asyncio.sleep(backoff)
                backoff = min(backoff * 2, longest)
            else:
                spec.state = "finished"
                log.info("task=%s event=finished", spec.name)
                return


async def _homed(device: Device, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not (device.homed and device.state == DeviceState.READY):
        if device.fault is not None:
            raise NotReady(f"{device.name} faulted while homing: {device.fault}")
        if time.monotonic() > deadline:
            raise NotReady(f"{device.name} did not finish homing within {timeout:.0f} s")
        await asyncio.sleep(0.05)
