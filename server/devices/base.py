"""The contract every device shares: lifecycle, states, latched faults, motion guard.

A device runs as its own task (``start``): connect, home, then poll its position while
ready. Any ``DeviceError`` latches a fault: the device enters FAULTED, listeners (the
supervisor) halt every other device, and the device refuses motion until ``reset``. While
faulted the task keeps reconnecting in the background with backoff, so that a reset can
succeed as soon as the cause has gone.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from abc import ABC, abstractmethod
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from typing import Any

from server.devices.errors import DeviceDisconnected, DeviceError, NotReady
from server.devices.events import DeviceState, EventBus, StateEvent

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

    @property
    def was_clipped(self) -> bool:
        return bool(self.clipped)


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

    def latch(self, message: str) -> None:
        """Latch a fault. Idempotent: the first message is kept until reset."""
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

    async def halt(self) -> None:
        """Stop motion. Failing to reach the device latches a fault but does not raise."""
        if not self.connected:
            return
        try:
            await self._halt()
        except DeviceError as e:
            self.latch(f"halt failed: {e}")

    def require_ready(self) -> None:
        if self.fault is not None:
            raise NotReady(f"{self.name} is faulted: {self.fault} (reset it first)")
        if not self.connected:
            raise NotReady(f"{self.name} is not connected")
        if not self.homed:
            raise NotReady(f"{self.name} is not homed")

    @contextlib.asynccontextmanager
    async def motion(self) -> AsyncIterator[None]:
        """Wrap a motion command: guard, MOVING state, fault latching on error."""
        self.require_ready()
        self._set_state(DeviceState.MOVING)
        try:
            yield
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
            if self.state == DeviceState.MOVING:
                self._set_state(DeviceState.READY)

    # -- the task -------------------------------------------------------------------------------

    def _set_state(self, state: DeviceState) -> None:
        if state == self.state:
            return
        prev, self.state = self.state, state
        log.info("device=%s state=%s previous=%s", self.name, state.value, prev.value)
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
                    await self._home()
                    self.homed = True
                    self._lost_since_home = False
                    self._set_state(DeviceState.READY)
                moving = await self._poll()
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
