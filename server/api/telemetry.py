"""Websocket telemetry: per-client subscriptions, bounded queues, snapshot then changes.

A client subscribes to topics (``state``, ``grasp``, ``events``; ``state`` optionally cut
down to some fields). It gets a snapshot of each, then: ``state`` as merge-patch changes at
its own rate (at most ``telemetry_hz``), and ``grasp`` and ``events`` as they happen. Every
message goes through the client's bounded queue; a client that lets it fill is dropped,
never waited for, so one stalled browser cannot hold up the loops or the other clients.
A message is encoded once, however many clients receive it; a state update's merge patch is
computed once for all the clients that are due with the same fields and the same last view.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from aiohttp import WSCloseCode

from server.api.errors import dumps, finite, invalid
from server.api.messages import (
    GRASP_MESSAGES,
    DeviceStateChange,
    Fault,
    Message,
    Snapshot,
    StateUpdate,
)
from server.api.redact import redact_text
from server.api.settings import ApiSettings
from server.api.ws_client import Client, StateSubscription
from server.daemon.control import ControlService
from server.daemon.supervisor import Supervisor
from server.devices.events import StateEvent

log = logging.getLogger("graspd.api.telemetry")
YIELD_EVERY = 10
"""Client updates between yields to the event loop in one telemetry tick."""

SNAPSHOT_EVENTS = 50
"""Device events the ``events`` snapshot holds."""


def merge_patch(old: dict[str, Any], new: dict[str, Any]) -> dict[str, Any]:
    """What turns ``old`` into ``new`` (RFC 7396): changed keys only, removed ones null."""
    out: dict[str, Any] = {}
    for key, value in new.items():
        if key not in old:
            out[key] = value
            continue
        before = old[key]
        if isinstance(before, dict) and isinstance(value, dict):
            inner = merge_patch(before, value)
            if inner:
                out[key] = inner
        elif before != value:
            out[key] = value
    for key in old:
        if key not in new:
            out[key] = None
    return out


def pick(state: dict[str, Any], paths: list[str]) -> dict[str, Any]:
    """The parts of ``state`` at the dotted ``paths``, nested as in ``state``."""
    out: dict[str, Any] = {}
    for path in paths:
        node: Any = state
        keys = path.split(".")
        for key in keys:
            if not isinstance(node, dict) or key not in node:
                raise KeyError(path)
            node = node[key]
        target = out
        for key in keys[:-1]:
            target = target.setdefault(key, {})
        target[keys[-1]] = node
    return out


class Telemetry:
    def __init__(
        self,
        state: Callable[[], dict[str, Any]],
        supervisor: Supervisor,
        control: ControlService,
        settings: ApiSettings,
    ) -> None:
        self._state = state
        self._supervisor = supervisor
        self._control = control
        self.settings = settings
        self.clients: set[Client] = set()
        self._unsubscribe: list[Callable[[], None]] = []
        self._sampler: asyncio.Task[None] | None = None
        self._wake = asyncio.Event()

    # -- lifecycle -----------------------------------------------------------------------------

    def start(self) -> None:
        self._unsubscribe = [
            self._supervisor.bus.subscribe(self._on_device_event),
            self._control.subscribe(self._on_control_event),
        ]
        self._sampler = asyncio.create_task(self._sample(), name="telemetry-sampler")

    async def close(
        self, code: int = WSCloseCode.GOING_AWAY, reason: str = "shutting down"
    ) -> None:
        """Close every client (1001 on shutdown), stop the sampler and the listeners."""
        for unsubscribe in self._unsubscribe:
            with contextlib.suppress(ValueError):
                unsubscribe()
        self._unsubscribe = []
        clients = list(self.clients)
        for client in clients:
            client.drop(code, reason)
        await asyncio.gather(*(c.finish() for c in clients), return_exceptions=True)
        if self._sampler is not None:
            self._sampler.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._sampler

    def add(self, client: Client) -> None:
        self.clients.add(client)

    def remove(self, client: Client) -> None:
        self.clients.discard(client)

    # -- subscriptions -------------------------------------------------------------------------

    def subscribe(
        self,
        client: Client,
        topics: list[str],
        fields: list[str] | None,
        rate_hz: float | None,
    ) -> tuple[dict[str, Any], Callable[[], None]]:
        """Checks, subscribes; returns the reply and what sends the snapshots after it."""
        rate = min(rate_hz or self.settings.telemetry_hz, self.settings.telemetry_hz)
        state = finite(self._state())
        if fields:
            for path in fields:
                try:
                    pick(state, [path])
                except KeyError:
                    raise invalid("invalid_value", f"the state has no field {path!r}") from None
        client.topics |= set(topics)
        if "state" in topics:
            # Not due before its snapshot has gone out (that sets when it is due).
            client.state = StateSubscription(fields or None, 1.0 / rate, due=math.inf)
            self._wake.set()

        def snapshots() -> None:
            for topic in topics:
                client.send_message(Snapshot(topic, time.time(), self._snapshot(topic, client)))

        reply = {"topics": sorted(client.topics), "rate_hz": rate, "fields": fields or None}
        return reply, snapshots

    def unsubscribe(self, client: Client, topics: list[str] | None) -> dict[str, Any]:
        client.topics -= set(topics) if topics else set(client.topics)
        if "state" not in client.topics:
            client.state = None
        return {"topics": sorted(client.topics)}

    def _snapshot(self, topic: str, client: Client) -> Any:
        if topic == "state":
            sub = client.state
            assert sub is not None
            state = self._view(sub, finite(self._state()))
            sub.last = state
            sub.due = time.monotonic() + sub.period_s
            return state
        if topic == "grasp":
            running = self._control.running
            grasps = self._control.grasps()
            record = running or (grasps[-1] if grasps else None)
            return record.as_dict() if record is not None else None
        events = self._supervisor.events()[-SNAPSHOT_EVENTS:]
        return [_event_dict(e) for e in events]

    @staticmethod
    def _view(sub: StateSubscription, state: dict[str, Any]) -> dict[str, Any]:
        return pick(state, sub.fields) if sub.fields else state

    # -- pushing ----------------------------------------------------------------------------------

    def _fan_out(self, message: Message) -> None:
        text: str | None = None  # encoded once, only if someone wants it
        for client in list(self.clients):
            if message.TOPIC in client.topics:
                text = text or dumps(message.notification())
                client.send(text)

    def _on_device_event(self, event: StateEvent) -> None:
        data = _event_dict(event)
        self._fan_out(DeviceStateChange.from_data(data))
        if event.state.value == "faulted":
            self._fan_out(Fault(event.device, event.fault, event.time))

    def _on_control_event(self, kind: str, data: dict[str, Any]) -> None:
        cls = GRASP_MESSAGES.get(kind)
        if cls is None:
            return
        running = self._control.running
        extra: dict[str, Any] = {"time": data.get("time") or time.time()}
        if data.get("id") is None and running is not None:
            extra["id"] = running.id  # the ballistic phase does not know its grasp
        self._fan_out(cls.from_data(data, **extra))

    async def _sample(self) -> None:
        """State changes at each client's rate; the state is taken once per tick."""
        loop = asyncio.get_running_loop()
        tick = 1.0 / self.settings.telemetry_hz
        next_t = loop.time()
        while True:
            subs = [c for c in self.clients if c.state is not None and c.dropped is None]
            if not subs:
                self._wake.clear()
                await self._wake.wait()
                next_t = loop.time()
                continue
            now = time.monotonic()
            due = [c for c in subs if c.state is not None and now >= c.state.due - tick / 2]
            if due:
                try:
                    state = finite(self._state())
                except Exception:
                    log.exception("event=state_failed")
                    state = None
                if state is not None:
                    shared = _Tick()
                    for k, client in enumerate(due, 1):
                        self._update(client, state, now, shared)
                        if k % YIELD_EVERY == 0:
                            # Let the control loops run between the clients' sends rather
                            # than wait for all of them.
                            await asyncio.sleep(0)
            next_t += tick
            delay = next_t - loop.time()
            if delay < -tick:
                next_t = loop.time()  # fell behind: carry on at the rate, not in a burst
            await asyncio.sleep(max(0.0, delay))

    def _update(self, client: Client, state: dict[str, Any], now: float, tick: _Tick) -> None:
        """Send ``client`` what changed; ``tick`` holds this tick's work for reuse.

        Clients that subscribed to the same fields and were last sent the very same view (one
        object: an earlier tick's, shared) need the same patch: it is computed and encoded
        once per such group, and only the client's own ``seq`` is spliced in.
        """
        sub = client.state
        assert sub is not None
        sub.due = max(sub.due + sub.period_s, now)
        fields = tuple(sub.fields) if sub.fields else None
        key = (fields, id(sub.last))
        patch = tick.patches.get(key)
        if patch is None:
            view = tick.views.get(fields)
            if view is None:
                try:
                    view = tick.views[fields] = self._view(sub, state)
                except KeyError:
                    return  # a subscribed field went away (a device removed): nothing to say
            changes = merge_patch(sub.last, view)
            changes.pop("time", None)  # the message carries its own
            text = _StateUpdateText(state.get("time", time.time()), changes) if changes else None
            patch = tick.patches[key] = _Patch(view, text, sub.last)
        sub.last = patch.view
        if patch.text is not None:
            sub.seq += 1
            client.send(patch.text.for_seq(sub.seq))


@dataclass
class _Tick:
    """One sampler tick's shared work."""

    views: dict[tuple[str, ...] | None, dict[str, Any]] = field(default_factory=dict)
    """The state as each set of fields sees it."""
    patches: dict[tuple[Any, ...], _Patch] = field(default_factory=dict)
    """By (fields, id of the last view sent)."""


@dataclass(frozen=True)
class _Patch:
    view: dict[str, Any]
    """What the clients of the group see now (their next ``last``)."""
    text: _StateUpdateText | None
    """The encoded update, None if nothing changed."""
    old: dict[str, Any]
    """The view the patch was computed from, held for the tick so that its id is not reused."""


class _StateUpdateText:
    """A ``StateUpdate`` notification encoded once, its per-client ``seq`` spliced in."""

    def __init__(self, t: float, changes: dict[str, Any]) -> None:
        marker = -1  # no client's seq: stands where each client's goes
        text = dumps(StateUpdate(t, marker, changes).notification())
        head, sep, tail = text.partition(f'"seq":{marker},')
        assert sep, text
        self._head, self._tail = head + '"seq":', "," + tail

    def for_seq(self, seq: int) -> str:
        return f"{self._head}{seq}{self._tail}"


def _event_dict(event: StateEvent) -> dict[str, Any]:
    return {
        "device": event.device,
        "state": event.state.value,
        "previous": event.previous.value,
        "fault": None if event.fault is None else redact_text(event.fault),
        "time": event.time,
    }
