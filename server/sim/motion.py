"""One-dimensional trapezoidal motion, as stepper and servo controllers execute it."""

from __future__ import annotations

import math
from dataclasses import dataclass

from server.sim.clock import SimClock


@dataclass
class Trapezoid:
    """A move from ``start`` to ``target`` at ``speed`` with ``accel`` (units/s, units/s^2)."""

    start: float
    target: float
    speed: float
    accel: float
    t0: float  # wall instant the move began

    def duration(self) -> float:
        """Device seconds the move takes."""
        dist = abs(self.target - self.start)
        if dist == 0 or self.speed <= 0:
            return 0.0
        a = self.accel if self.accel > 0 else math.inf
        t_acc = self.speed / a
        d_acc = 0.5 * a * t_acc**2 if math.isfinite(a) else 0.0
        if 2 * d_acc >= dist:  # triangular profile
            return 2 * math.sqrt(dist / a)
        return 2 * t_acc + (dist - 2 * d_acc) / self.speed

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


class Axis:
    """A motor axis whose position is a function of device time."""

    def __init__(self, clock: SimClock, position: float = 0.0) -> None:
        self.clock = clock
        self._move = Trapezoid(position, position, 0.0, 0.0, clock.now())

    def position(self) -> float:
        m = self._move
        return m.position_at(self.clock.device_elapsed(m.t0))

    def target(self) -> float:
        return self._move.target

    def moving(self) -> bool:
        m = self._move
        return self.clock.device_elapsed(m.t0) < m.duration()

    def remaining(self) -> float:
        """Device seconds until the current move ends."""
        m = self._move
        return max(0.0, m.duration() - self.clock.device_elapsed(m.t0))

    def move_to(self, target: float, speed: float, accel: float = 0.0) -> None:
        self._move = Trapezoid(self.position(), target, speed, accel, self.clock.now())

    def halt(self) -> None:
        """Stop where the axis is now (an instantaneous stop, as a halt command does)."""
        p = self.position()
        self._move = Trapezoid(p, p, 0.0, 0.0, self.clock.now())

    def set_position(self, position: float) -> None:
        """Teleport (used by resets and by the simulator's disturbances)."""
        self._move = Trapezoid(position, position, 0.0, 0.0, self.clock.now())

    async def wait(self) -> None:
        """Wait until the current move ends."""
        while self.moving():
            await self.clock.sleep_device(self.remaining())
