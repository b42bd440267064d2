"""Driver for a Directed Perception PTU-46 pan-tilt unit over its ASCII serial protocol.

Everything the controller needs about the unit is read from it at connect: resolution (PR,
TR), position limits (PN PX TN TX, narrowed by the user limits PNU PXU TNU TXU where the
firmware has them) and speed bounds (PL PU TL TU). Replies are parsed in any echo and
feedback mode (``replies``). Motion uses absolute position commands; waiting polls the
actual speeds (PD, TD) until both are zero, so the line is never held for long and a halt
takes effect during a move.

A halt is sent ahead of any request in flight (``send_urgent``) and then once more in turn,
which confirms the unit answers and stops a move whose command was already on the wire.

Position commands pass the device's gate as they are written. An offset is resolved to an
absolute target inside the motion lock: from the last commanded target while the unit is
still moving toward it, else from the position read fresh.
"""

from __future__ import annotations

import asyncio
import logging
import math
from dataclasses import dataclass
from typing import Any

from server.devices.base import CommandResult, Gate
from server.devices.errors import (
    DeviceDisconnected,
    DeviceReportedError,
    DeviceTimeout,
    LimitError,
    ProtocolError,
)
from server.devices.events import EventBus
from server.devices.ptu.base import PanTiltBase
from server.devices.ptu.dperception.config import PtuConfig
from server.devices.ptu.dperception.replies import Reply, reply_reader
from server.devices.serial_line import SerialLine

log = logging.getLogger("graspd.devices.ptu")

ARCSEC = math.pi / (180.0 * 3600.0)
RESET_TIMEOUT_S = 60.0  # R seeks both limit switches of both axes
WAIT_POLL_S = 0.01  # between polls while waiting for a move to end
AXES = ("pan", "tilt")


@dataclass(frozen=True)
class UnitFacts:
    """What the unit told us at connect, in its own units."""

    resolution_rad: dict[str, float]
    limits: dict[str, tuple[int, int]]  # positions
    speed_bounds: dict[str, tuple[int, int]]  # positions/sec
    speed: dict[str, int]  # the target speeds set at connect, positions/sec
    accel: dict[str, int]  # positions/sec^2


class PanTiltUnit(PanTiltBase):
    def __init__(self, name: str, config: PtuConfig, bus: EventBus | None = None) -> None:
        super().__init__(name, bus, config.poll_interval_s)
        self.config = config
        self.line = SerialLine(config.serial)
        self.facts: UnitFacts | None = None
        self._pos: dict[str, int | None] = {"pan": None, "tilt": None}
        self._speeds: dict[str, int] = {"pan": 0, "tilt": 0}
        self._halts = 0  # counts halts, so that a move can tell one came in meanwhile
        self._target: dict[str, int] | None = None  # the last commanded target, positions

    # -- talking to the unit ---------------------------------------------------------------

    async def _tx(
        self,
        command: str,
        *,
        query: bool = False,
        timeout: float | None = None,
        gate: Gate | None = None,
    ) -> Reply:
        payload = (command + " ").encode("ascii")
        t = self.config.timeout_s if timeout is None else timeout
        check = gate.check if gate is not None else None
        reply = await self.line.transact(payload, reply_reader(payload, query), t, gate=check)
        assert reply is not None
        if not reply.ok:
            raise DeviceReportedError(f"{self.name}: {command!r} refused: ! {reply.text}")
        return reply

    async def _query(self, command: str) -> float:
        return (await self._tx(command, query=True)).number()

    async def _query_int(self, command: str) -> int:
        return round(await self._query(command))

    async def _refresh(self) -> bool:
        """Read speeds, then positions (final once the speeds are zero); True while moving."""
        for axis, letter in zip(AXES, "PT", strict=True):
            self._speeds[axis] = await self._query_int(letter + "D")
        for axis, letter in zip(AXES, "PT", strict=True):
            self._pos[axis] = await self._query_int(letter + "P")
        return any(self._speeds.values())

    # -- Device -----------------------------------------------------------------------------

    async def _connect(self) -> None:
        await self.line.open()
        if self.config.set_mode:
            await self._tx("EE")
            await self._tx("FT")
        await self._tx("I")  # immediate execution: position commands must not wait for A
        mode = (await self._tx("C", query=True)).text.lower()
        if "velocity" in mode or mode in ("v", "cv"):  # verbose or terse
            await self._tx("CI")  # PS must be a speed, not a signed velocity
        self.facts = await self._learn()
        await self._refresh()
        log.info("device=%s connected facts=%s", self.name, self.facts)

    async def _learn(self) -> UnitFacts:
        res = {a: await self._query(ch + "R") * ARCSEC for a, ch in zip(AXES, "PT", strict=True)}
        limits: dict[str, tuple[int, int]] = {}
        bounds: dict[str, tuple[int, int]] = {}
        for axis, ch in zip(AXES, "PT", strict=True):
            low, high = await self._query_int(ch + "N"), await self._query_int(ch + "X")
            try:
                low = max(low, await self._query_int(ch + "NU"))
                high = min(high, await self._query_int(ch + "XU"))
            except DeviceReportedError:
                log.info("device=%s has no user limits", self.name)  # older firmware
            limits[axis] = (low, high)
            bounds[axis] = (await self._query_int(ch + "L"), await self._query_int(ch + "U"))
            if not (res[axis] > 0 and low < high and 0 <= bounds[axis][0] <= bounds[axis][1]):
                raise ProtocolError(
                    f"implausible {axis} facts: resolution {res[axis]} rad, "
                    f"limits {limits[axis]}, speed bounds {bounds[axis]}"
                )
        speed: dict[str, int] = {}
        accel: dict[str, int] = {}
        for axis, ch in zip(AXES, "PT", strict=True):
            low, high = bounds[axis]
            wanted = round(math.radians(self.config.speed_deg_s) / res[axis])
            speed[axis] = min(max(wanted, low, 1), high)
            if speed[axis] != wanted:
                log.warning("device=%s %s speed clipped to %d", self.name, axis, speed[axis])
            accel[axis] = max(1, round(math.radians(self.config.accel_deg_s2) / res[axis]))
            await self._tx(f"{ch}S{speed[axis]}")
            await self._tx(f"{ch}A{accel[axis]}")
        return UnitFacts(res, limits, bounds, speed, accel)

    async def _disconnect(self) -> None:
        await self.line.close()

    async def _home(self) -> None:
        self._target = None
        if self.config.reset_on_home:
            await self._tx("R", timeout=RESET_TIMEOUT_S, gate=self.homing_gate)
        await self._refresh()

    async def _poll(self) -> bool:
        return await self._refresh()

    async def _halt(self) -> None:
        self._halts += 1
        self._target = None
        self.line.send_urgent(b"H ")
        await self._tx("H")

    def position(self) -> dict[str, Any]:
        pan, tilt = self.angles()
        return {
            "pan_deg": None if math.isnan(pan) else math.degrees(pan),
            "tilt_deg": None if math.isnan(tilt) else math.degrees(tilt),
        }

    def info(self) -> dict[str, Any]:
        f = self.facts
        if f is None:
            return {}
        return {
            "resolution_rad": dict(f.resolution_rad),
            "limits_rad": self.limits_rad(),
            "limits_positions": dict(f.limits),
            "speed_bounds_positions_s": dict(f.speed_bounds),
        }

    # -- PanTiltBase ------------------------------------------------------------------------

    def angles(self) -> tuple[float, float]:
        f = self.facts
        out = []
        for axis in AXES:
            p = self._pos[axis]
            out.append(math.nan if f is None or p is None else p * f.resolution_rad[axis])
        return out[0], out[1]

    def limits_rad(self) -> dict[str, tuple[float, float]]:
        f = self.facts
        if f is None:
            return {}
        return {
            a: (f.limits[a][0] * f.resolution_rad[a], f.limits[a][1] * f.resolution_rad[a])
            for a in AXES
        }

    async def move_to(self, pan_rad: float, tilt_rad: float, *, wait: bool = True) -> CommandResult:
        _require_finite(pan_rad=pan_rad, tilt_rad=tilt_rad)
        async with self.motion() as gate:
            return await self._move({"pan": pan_rad, "tilt": tilt_rad}, wait, gate)

    async def move_by(
        self, dpan_rad: float, dtilt_rad: float, *, wait: bool = True
    ) -> CommandResult:
        """Offsets from the last commanded target while the unit still moves toward it, else
        from where it is now (read fresh, not the last poll); the result's ``requested``
        holds the absolute targets they make."""
        _require_finite(dpan_rad=dpan_rad, dtilt_rad=dtilt_rad)
        async with self.motion() as gate:
            moving = await self._refresh()
            f = self.facts
            if moving and self._target is not None and f is not None:
                pan = self._target["pan"] * f.resolution_rad["pan"]
                tilt = self._target["tilt"] * f.resolution_rad["tilt"]
            else:
                pan, tilt = self.angles()
            return await self._move({"pan": pan + dpan_rad, "tilt": tilt + dtilt_rad}, wait, gate)

    # -- motion -------------------------------------------------------------------------------

    async def _move(self, target_rad: dict[str, float], wait: bool, gate: Gate) -> CommandResult:
        f = self.facts
        if f is None:
            raise DeviceDisconnected(f"{self.name} has not been connected")
        targets: dict[str, int] = {}
        clipped: list[str] = []
        for axis in AXES:
            p = round(target_rad[axis] / f.resolution_rad[axis])
            low, high = f.limits[axis]
            if not low <= p <= high:
                clipped.append(f"{axis}_rad")
            targets[axis] = min(max(p, low), high)
        start = {a: self._pos[a] for a in AXES}
        halts = self._halts
        self._target = dict(targets)
        for axis, ch in zip(AXES, "PT", strict=True):
            await self._tx(f"{ch}P{targets[axis]}", gate=gate)
            if self._halts != halts:
                await self._tx("H")  # the move may have started after the halt: stop it
                break
        if wait:
            await self._wait_stopped(self._move_budget(start, targets))
        interrupted = self._halts != halts
        if interrupted:
            self._target = None  # stopped short: the next offset starts from the position
        return CommandResult(
            requested={f"{a}_rad": target_rad[a] for a in AXES},
            sent={f"{a}_rad": targets[a] * f.resolution_rad[a] for a in AXES},
            clipped=clipped,
            interrupted=interrupted,
            reached=self.position(),
        )

    def _move_budget(self, start: dict[str, int | None], targets: dict[str, int]) -> float:
        """Wall seconds after which a move that has not ended counts as stuck: twice the
        planned time, plus time for the polls."""
        f = self.facts
        assert f is not None
        planned = 0.0
        for a in AXES:
            s0 = start[a]
            dist = abs(targets[a] - s0) if s0 is not None else 0
            planned = max(planned, dist / f.speed[a] + f.speed[a] / f.accel[a])
        return 2.0 * planned + 4.0 * self.config.timeout_s + 1.0

    async def _wait_stopped(self, budget_s: float) -> None:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + budget_s
        while await self._refresh():
            if loop.time() > deadline:
                raise DeviceTimeout(f"{self.name}: still moving after {budget_s:.1f} s")
            await asyncio.sleep(WAIT_POLL_S)


def _require_finite(**values: float) -> None:
    for name, v in values.items():
        if not math.isfinite(v):
            raise LimitError(f"{name} must be finite, got {v!r}")
