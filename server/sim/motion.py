"""One-dimensional trapezoidal motion, as stepper and servo controllers execute it."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from server.sim.backend import Backend
    from server.sim.clock import SimClock


@dataclass
class Trapezoid:
    """A move from ``start`` to ``target`` at ``speed`` with ``accel`` (units/s, units/s^2)."""

    start: float
    target: float
    speed: float
    accel: float
    t0: float  # device instant the move began

    def __post_init__(self) -> None:
        # The world asks every axis when its move ends at each look: computed once.
        self._duration = self._compute_duration()

    def duration(self) -> float:
        """Device seconds the move takes."""
        return self._duration

    def _compute_duration(self) -> float:
        dist = abs(self.target - self.start)
        if dist == 0 or self.speed <= 0:
            return 0.0
        a = self.accel if self.accel > 0 else math.inf
        t_acc = self.speed / a
        d_acc = 0.5 * a * t_acc**2 if math.isfinite(a) else 0.0
        if 2 * d_acc >= dist:  # triangular profile
            return 2 * math.sqrt(dist / a)
        return 2 * t_acc + (dist - 2 * d_acc) / self.speed

    def end(self) -> float:
        """Device instant the move ends."""
        return self.t0 + self.duration()

    def position_at(self, t: float) -> float:
        """Position ``t`` device seconds after the start."""
        dist = abs(self.target - self.start)
        total = self.duration()
        if t >= total or dist == 0:
            return self.target
        sign = 1.0 if self.target > self.start else -1.0
        a = self.accel if self.accel > 0 else math.inf
        if not math.isfinite(a):
            return self.start + sign * self.speed * t
        v_peak = min(self.speed, math.sqrt(a * dist))
        t_acc = v_peak / a
        if t < t_acc:
            s = 0.5 * a * t**2
        elif t < total - t_acc:
            s = 0.5 * a * t_acc**2 + v_peak * (t - t_acc)
        else:
            s = dist - 0.5 * a * (total - t) ** 2
        return self.start + sign * s


@dataclass(frozen=True)
class Move:
    """One axis's part of a move that starts on several axes at the same instant."""

    axis: Axis
    target: float
    speed: float
    accel: float = 0.0


class Axis:
    """One actuated degree of freedom of the world, as a device's controller commands it.

    The backend that made it owns it: the commanded move lives here, in the backend's device
    time, and ``position`` is where the backend has the joint (for a kinematic joint the
    commanded profile; a physical one, a jaw, may stop short of it on an object).
    """

    def __init__(self, backend: Backend, name: str, position: float = 0.0) -> None:
        self.backend = backend
        self.name = name
        self.move = Trapezoid(position, position, 0.0, 0.0, 0.0)

    @property
    def clock(self) -> SimClock:
        return self.backend.clock

    def commanded(self, t: float) -> float:
        """The commanded position at device instant ``t``."""
        m = self.move
        return m.position_at(max(0.0, t - m.t0))

    def position(self) -> float:
        return self.backend.position(self)

    def target(self) -> float:
        return self.move.target

    def moving(self) -> bool:
        return self.remaining() > 0

    def remaining(self) -> float:
        """Device seconds until the current move ends."""
        return max(0.0, self.move.end() - self.backend.now())

    def velocity(self) -> float:
        """Commanded speed now (units/s), from the profile around now."""
        t, h = self.backend.now(), 1e-3
        t0 = max(self.move.t0, t - h)
        return (self.commanded(t + h) - self.commanded(t0)) / (t + h - t0)

    def move_to(self, target: float, speed: float, accel: float = 0.0) -> None:
        self.backend.move([Move(self, target, speed, accel)])

    def halt(self) -> None:
        """Stop where the axis is now (an instantaneous stop, as a halt command does)."""
        self.backend.hold(self)

    def set_position(self, position: float) -> None:
        """Teleport (used by resets and by the simulator's disturbances)."""
        self.backend.teleport(self, position)

    async def wait(self) -> None:
        """Wait until the current move ends."""
        while self.moving():
            await self.clock.sleep_device(self.remaining())
