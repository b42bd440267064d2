"""A pan-tilt head of two STS3215 servos, with the Directed Perception units' contract.

Angles are counts from nominal zeros (4096 a turn), clipped to the head's limits and the
servos' own angle limits (read at connect), both before the gate is taken. The two servos
start together (one sync write of goals); waiting polls the servos' ``moving`` flags, so a
halt (goals set to where they are) takes effect during a move. An offset is resolved inside
the motion lock from the position read fresh.
"""

from __future__ import annotations

import math
from typing import Any

from server.devices.base import CommandResult, Gate
from server.devices.errors import LimitError, NotReady
from server.devices.events import EventBus
from server.devices.feetech.device import ServoGroupDevice
from server.devices.ptu.base import PanTiltBase
from server.devices.ptu.sts.config import StsPanTiltConfig

AXES = ("pan", "tilt")
STEP_RAD = 2 * math.pi / 4096


class StsPanTilt(ServoGroupDevice, PanTiltBase):
    config: StsPanTiltConfig

    def __init__(self, name: str, config: StsPanTiltConfig, bus: EventBus | None = None) -> None:
        super().__init__(name, bus, config.poll_interval_s)
        self.config = config
        self._init_servos(config.ids)
        self._limits: dict[str, tuple[int, int]] = {}

    # -- counts <-> angles --------------------------------------------------------------------

    def _angle(self, k: int, raw: int) -> float:
        c = self.config
        return c.direction[k] * (raw - c.zero_raw[k]) * STEP_RAD

    def _raw_of(self, k: int, angle: float) -> int:
        c = self.config
        return round(c.zero_raw[k] + c.direction[k] * angle / STEP_RAD)

    def _learn_limits(self, servo: dict[int, tuple[int, int]]) -> None:
        c = self.config
        for k, (axis, deg) in enumerate(
            zip(AXES, (c.pan_limits_deg, c.tilt_limits_deg), strict=True)
        ):
            a, b = (self._raw_of(k, math.radians(d)) for d in deg)
            lo, hi = min(a, b), max(a, b)
            s_lo, s_hi = servo[c.ids[k]]
            if not s_lo == s_hi == 0:
                lo, hi = max(lo, s_lo), min(hi, s_hi)
            lo, hi = max(lo, 0), min(hi, 4095)
            if lo >= hi:
                raise LimitError(f"{self.name}: {axis} has no range left within the servo's limits")
            self._limits[axis] = (lo, hi)

    # -- Device -------------------------------------------------------------------------------

    def position(self) -> dict[str, Any]:
        pan, tilt = self.angles()
        return {
            "pan_deg": None if math.isnan(pan) else math.degrees(pan),
            "tilt_deg": None if math.isnan(tilt) else math.degrees(tilt),
        }

    def info(self) -> dict[str, Any]:
        return {
            "protocol": "Feetech STS (two STS3215)",
            "servo_ids": list(self.config.ids),
            "resolution_rad": dict.fromkeys(AXES, STEP_RAD),
            "limits_rad": self.limits_rad(),
        }

    # -- PanTiltBase --------------------------------------------------------------------------

    def angles(self) -> tuple[float, float]:
        if self._raw is None:
            return math.nan, math.nan
        ids = self.config.ids
        return self._angle(0, self._raw[ids[0]]), self._angle(1, self._raw[ids[1]])

    def limits_rad(self) -> dict[str, tuple[float, float]]:
        out = {}
        for k, axis in enumerate(AXES):
            if axis not in self._limits:
                return {}
            a, b = (self._angle(k, r) for r in self._limits[axis])
            out[axis] = (min(a, b), max(a, b))
        return out

    async def move_to(self, pan_rad: float, tilt_rad: float, *, wait: bool = True) -> CommandResult:
        _require_finite(pan_rad=pan_rad, tilt_rad=tilt_rad)
        async with self.motion() as gate:
            return await self._move({"pan": pan_rad, "tilt": tilt_rad}, wait, gate)

    async def move_by(
        self, dpan_rad: float, dtilt_rad: float, *, wait: bool = True
    ) -> CommandResult:
        _require_finite(dpan_rad=dpan_rad, dtilt_rad=dtilt_rad)
        async with self.motion() as gate:
            self._raw = await self.group.present(self._bus())  # fresh, not the last poll
            pan, tilt = self.angles()
            return await self._move({"pan": pan + dpan_rad, "tilt": tilt + dtilt_rad}, wait, gate)

    async def _move(self, target: dict[str, float], wait: bool, gate: Gate) -> CommandResult:
        if not self._limits:
            raise NotReady(f"{self.name} has not been connected")
        ids = self.config.ids
        goals: dict[int, int] = {}
        clipped: list[str] = []
        for k, axis in enumerate(AXES):
            raw = self._raw_of(k, target[axis])
            lo, hi = self._limits[axis]
            if not lo <= raw <= hi:
                clipped.append(f"{axis}_rad")
            goals[ids[k]] = min(max(raw, lo), hi)
        here = self._raw or {}
        dist = {i: abs(g - here.get(i, g)) for i, g in goals.items()}
        top = max(1, round(math.radians(self.config.speed_deg_s) / STEP_RAD))
        far = max(dist.values(), default=0) or 1
        speeds = {i: max(20, round(top * d / far)) for i, d in dist.items()}
        halts = self._halts
        bus = self._bus()
        await self.group.go(bus, goals, speeds, gate.check)
        if wait:
            reached, _ = await self.group.wait(
                bus, goals, self.config.move_timeout_s, lambda: self._halts != halts
            )
            self._raw = {**here, **reached}
        return CommandResult(
            requested={f"{a}_rad": target[a] for a in AXES},
            sent={f"{a}_rad": self._angle(k, goals[ids[k]]) for k, a in enumerate(AXES)},
            clipped=clipped,
            interrupted=self._halts != halts,
            reached=self.position(),
        )


def _require_finite(**values: float) -> None:
    for name, v in values.items():
        if not math.isfinite(v):
            raise LimitError(f"{name} must be finite, got {v!r}")
