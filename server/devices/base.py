"""The contract every device shares: lifecycle, states, latched faults, motion guard.

A device runs as its own task (``start``): connect, home, then poll its position while
ready. Any ``DeviceError`` latches a fault: the device enters FAULTED, listeners (the
supervisor) halt every other device, and the device refuses motion until ``reset``. While
faulted the task keeps reconnecting in the background with backoff, so that a reset can
succeed as soon as the cause has gone.

The motion gate: every motion command runs inside ``motion()``, which takes the device's
commands one at a time and hands out a ``Gate``. Drivers pass ``gate.check`` to the serial
line, which calls it at the instant the command's bytes are written, under the line's lock.
It refuses when the device is faulted; when a latch or a halt came after the command was
given (``epoch``: everything queued behind an e-stop is dropped, even if a reset followed);
when the supervisor's ``interlock`` says no (an e-stop, a fault on any device); and when
another owner has taken the device (``ownership``). Nothing but ``reset`` clears a fault.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
from abc import ABC, abstractmethod
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from typing import Any

from server.devices.errors import DeviceDisconnected, DeviceError, MotionDropped, NotReady
from server.devices.events import DeviceState, EventBus, StateEvent
from server.devices.ownership import DeviceBusy, MotionOwners, current_owner

log = logging.getLogger("graspd.devices")


@dataclass(frozen=True)
class CommandResult:
    """What a motion command actually did, after safety checks (lerobot's convention)."""

    requested: dict[str, float]
    """The target as the caller asked for it, in API units."""
    sent: dict[str, float]
    """The target as it went out to the device, after clipping to the limits."""
    clipped: list[str] = field(default_factory=list)
    """Names of the fields that were clipped."""
    interrupted: bool = False
    """A halt (an e-stop, a fault elsewhere, a cancel) cut the motion short."""
    reached: dict[str, Any] | None = None
    """Where the device reported itself when the command ended (its ``position()``): for a
    move cut short, where it stopped."""

    @property
    def was_clipped(self) -> bool:
        return bool(self.clipped)


class Gate:
    """What a motion command must pass at the instant its bytes are written."""

    def __init__(self, device: Device, owner: str | None, *, interlocked: bool = True) -> None:
        self.device = device
        self.epoch = device.epoch
        """The device's epoch when the command was given."""
        self.owner = owner
        """The command's owner; None: no ownership check (homing, by the device's task)."""
        self.interlocked = interlocked
        """Whether the supervisor's interlock applies (not to homing after a reset)."""

    def check(self) -> None:
        d = self.device
        if d.fault is not None:
            raise MotionDropped(f"{d.name}: command dropped: {d.fault}")
        if d.epoch != self.epoch:
            raise MotionDropped(f"{d.name}: command dropped: halted after it was given")
        if self.interlocked and d.interlock is not None:
            why = d.interlock()
            if why is not None:
                raise MotionDropped(f"{d.name}: command dropped: {why}")
        owners = d.owners
        if self.owner is not None and owners is not None and not owners.holds(self.owner, d.name):
            raise DeviceBusy(f"{d.name}: command dropped: taken over by {owners.owner(d.name)}")


class Device(ABC):
    kind: str = "device"

    def __init__(self, name: str, bus: EventBus | None = None, poll_interval_s: float = 0.2):
        self.name = name
        self.bus = bus or EventBus()
        self.poll_interval_s = poll_interval_s
        self.state = DeviceState.DISCONNECTED
        self.fault: str | None = None
        self.homed = False
        self.connected = False
        self._task: asyncio.Task[None] | None = None
        self._reset_event = asyncio.Event()
        self._closing = False
        self._lost_since_home = False
        self.epoch = 0
        """Bumped by every latch and halt: commands given before then are dropped."""
        self.interlock: Callable[[], str | None] | None = None
        """Set by the supervisor: why no device may move now (an e-stop, a fault), or None."""
        self.owners: MotionOwners | None = None
        """Set by the supervisor: who drives which device (None: no ownership checks)."""
        self.homing_gate = Gate(self, None, interlocked=False)
        """The gate of the homing under way (made by the device's task before ``_home``)."""
        self._motion_lock = asyncio.Lock()
        self.polled_at = 0.0
        """When (monotonic) the last poll that was answered began."""

    # -- what a driver implements ---------------------------------------------------------

    @abstractmethod
    async def _connect(self) -> None:
        """Open the port and learn the device (resolution, limits, mode). Raise DeviceError."""

    @abstractmethod
    async def _disconnect(self) -> None:
        """Close the port; must not raise."""

    @abstractmethod
    async def _home(self) -> None:
        """Reference the axes (no motion is allowed before)."""

    @abstractmethod
    async def _poll(self) -> bool:
        """Refresh the position; return True while the device is moving."""

    @abstractmethod
    async def _halt(self) -> None:
        """Stop all motion now."""

    @abstractmethod
    def position(self) -> dict[str, Any]:
        """The last known position, in API units."""

    def info(self) -> dict[str, Any]:
        """Static facts learnt at connect (resolution, limits)."""
        return {}

    # -- lifecycle --------------------------------------------------------------------------

    async def start(self) -> None:
        self._closing = False
        self._task = asyncio.create_task(self._run(), name=f"device-{self.name}")

    async def close(self) -> None:
        self._closing = True
        if self.connected:
            with contextlib.suppress(DeviceError, OSError):
                await asyncio.wait_for(self._halt(), 1.0)
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        await self._disconnect()
        self.connected = False
        self._set_state(DeviceState.DISCONNECTED)

    def snapshot(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "state": self.state.value,
            "connected": self.connected,
            "homed": self.homed,
            "fault": self.fault,
            "position": self.position(),
            "info": self.info(),
        }

    # -- faults -------------------------------------------------------------------------------

    async def heard_from(self, since: float, timeout_s: float = 10.0) -> bool:
        """Wait for a poll begun at or after ``since`` to be answered (True), or for a
        fault (False): a device gone quiet is found out by its own reply timeout, so
        whoever must tell a fault from something else waits here for the device's word."""
        deadline = time.monotonic() + timeout_s
        while self.fault is None and self.polled_at < since:
            if time.monotonic() > deadline:
                return False
            await asyncio.sleep(0.01)
        return self.fault is None

    def latch(self, message: str) -> None:
        """Latch a fault. Idempotent: the first message is kept until reset. Whatever was
        queued for the device is dropped at its gate."""
        self.epoch += 1
        if self.fault is None:
            self.fault = message
            log.error("device=%s fault=%s", self.name, message)
        self._set_state(DeviceState.FAULTED)

    async def reset(self) -> None:
        """Clear the latch; re-home if the connection was lost since the last homing."""
        self.fault = None
        self._reset_event.set()
        if self.state == DeviceState.FAULTED and self.connected:
            ready = self.homed and not self._lost_since_home
            self._set_state(DeviceState.READY if ready else DeviceState.HOMING)

    def interrupt(self) -> None:
        """Drop every command given so far (each fails at its gate); motion goes on."""
        self.epoch += 1

    async def halt(self) -> None:
        """Stop motion and drop whatever is queued. Failing to reach the device latches a
        fault but does not raise."""
        self.epoch += 1
        if not self.connected:
            return
        try:
            await self._halt()
        except DeviceError as e:
            self.latch(f"halt failed: {e}")

    async def stop(self) -> None:
        """A controlled stop (a cancelled grasp): halt, then leave the device ready where it
        stopped, with no fault."""
        await self.halt()
        await self.recover()

    async def quiesce(self, timeout: float = 5.0) -> None:
        """Wait for the motion command in flight (if any) to end; a halt ends it soon."""
        with contextlib.suppress(TimeoutError):
            async with asyncio.timeout(timeout), self._motion_lock:
                pass

    async def recover(self) -> None:
        """After a controlled halt: clear the halt's own state (the driver's ``_recover``)
        and refresh the position, once the command the halt cut short has ended. A device
        that cannot be brought back latches a fault."""
        if not self.connected or self.fault is not None:
            return
        try:
            async with self._motion_lock:
                await self._recover()
        except DeviceError as e:
            self.latch(f"recovery after a stop failed: {e}")

    async def _recover(self) -> None:  # noqa: B027 - optional hook
        """After a controlled stop: clear the halt's state, refresh the position."""

    def require_ready(self) -> None:
        if self.fault is not None:
            raise NotReady(f"{self.name} is faulted: {self.fault} (reset it first)")
        if not self.connected:
            raise NotReady(f"{self.name} is not connected")
        if not self.homed:
            raise NotReady(f"{self.name} is not homed")

    @contextlib.asynccontextmanager
    async def motion(self) -> AsyncIterator[Gate]:
        """Wrap a motion command: the gate (its epoch taken now, as the command is given),
        one command at a time, MOVING state, fault latching on a device error."""
        owner = current_owner.get()
        gate = Gate(self, owner)
        self.require_ready()
        owners = self.owners
        if owners is not None:
            # Held for the command's length (counted: the owner may hold it already, as a
            # grasp does); DeviceBusy if another owner drives the device.
            owners.acquire(owner, [self.name])
        try:
            async with self._motion_lock:
                gate.check()  # dropped while it waited its turn: nothing to send
                self._set_state(DeviceState.MOVING)
                try:
                    yield gate
                finally:
                    if self.state == DeviceState.MOVING:
                        self._set_state(DeviceState.READY)
        except NotReady:
            raise  # refused at the gate: nothing was sent, nothing to latch
        except DeviceError as e:
            self.latch(str(e))
            if isinstance(e, DeviceDisconnected):
                # Lost now, not at the next quiet poll: a reset must re-home.
                await self._drop()
            # Callers several devices away (a grasp's outcome) need to know which one.
            if str(e).startswith(f"{self.name}:"):
                raise
            raise type(e)(f"{self.name}: {e}") from e
        finally:
            if owners is not None:
                owners.release(owner, [self.name])

    # -- the task -------------------------------------------------------------------------------

    def _set_state(self, state: DeviceState) -> None:
        if state == self.state:
            return
        prev, self.state = self.state, state
        # Ready/moving flips with every command: debug, or the log is all state changes.
        # Faults are logged at error by latch(); connections and homing still show here.
        level = logging.INFO if DeviceState.MOVING not in (state, prev) else logging.DEBUG
        log.log(level, "device=%s state=%s previous=%s", self.name, state.value, prev.value)
        self.bus.publish(StateEvent(self.name, state, prev, self.fault))

    async def _run(self) -> None:
        backoff = 0.2
        while not self._closing:
            try:
                if not self.connected:
                    if self.fault is None:
                        self._set_state(DeviceState.CONNECTING)
                    await self._connect()
                    self.connected = True
                    backoff = 0.2
                if self.fault is not None:
                    # Latched: stay connected and quiet until someone resets.
                    self._reset_event.clear()
                    with contextlib.suppress(TimeoutError):
                        await asyncio.wait_for(self._reset_event.wait(), 0.5)
                    if self.fault is not None:
                        await self._poll_quietly()
                    continue
                if not self.homed or self._lost_since_home:
                    self._set_state(DeviceState.HOMING)
                    self.homed = False
                    self.homing_gate = Gate(self, None, interlocked=False)
                    await self._home()
                    self.homed = True
                    self._lost_since_home = False
                    self._set_state(DeviceState.READY)
                began = time.monotonic()
                moving = await self._poll()
                self.polled_at = began
                if self.state in (DeviceState.READY, DeviceState.MOVING, DeviceState.HOMING):
                    self._set_state(DeviceState.MOVING if moving else DeviceState.READY)
                await asyncio.sleep(self.poll_interval_s)
            except asyncio.CancelledError:
                raise
            except DeviceError as e:
                self.latch(str(e))
                await self._drop()
                await asyncio.sleep(backoff)
                backoff = min(backoff * 2, 2.0)
            except Exception as e:  # a driver bug must not kill the daemon
                log.exception("device=%s unexpected error", self.name)
                self.latch(f"internal error: {e!r}")
                await self._drop()
                await asyncio.sleep(backoff)

    async def _poll_quietly(self) -> None:
        """While latched, check the link is alive; a dead link is dropped for a reconnect."""
        try:
            await self._poll()
        except DeviceError:
            await self._drop()

    async def _drop(self) -> None:
        await self._disconnect()
        if self.connected:
            self._lost_since_home = True
        self.connected = False
