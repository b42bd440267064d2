"""Emulator of a Directed Perception PTU-46-17.5 pan-tilt unit, byte for byte.

Wording and framing live in ``ptu_protocol``; this module holds the unit's state and what
each command does to it. Behaviour docs/rig.md leaves open, as chosen here:

- power-up: echo on, verbose, immediate execution, independent control mode, soft limits
  enforced; speeds PS 1000, PA 2000, PB 100, PL 10, PU 6000 positions/sec (Tilt alike);
- motion is trapezoidal from rest at the set speed and acceleration (the base speed is
  stored and reported but not modelled); a speed change during a move re-plans it;
- ``PO`` is an offset from the current position (from the pending target in slaved mode);
  ``PO`` queried reports the target position;
- ``PD<n>`` adds ``n`` to the target speed; ``PD`` queried reports the actual speed (0 only
  when the axis has stopped);
- ``LD`` lifts the soft limits; moves then stop at the hard stops, 30 positions beyond;
- ``PN PX TN TX`` are the factory limits (query-only); ``PNU PXU TNU TXU`` set user limits
  inside them, and the narrower pair is enforced;
- slaved mode (``S``) stores position commands until ``A``; ``I`` returns to immediate mode
  but leaves stored targets for the next ``A``; a halt drops them;
- ``CV`` (pure velocity): ``PS<n>`` runs the axis toward its limit at signed speed ``n``,
  ``PS0`` stops it; ``PP`` still works, at ``|PS|``. Changing the control mode halts both
  axes;
- ``R`` seeks tilt then pan limit switches, comes back to 0 and replies ``!T!T!P!P*``. It
  restores the calibration zero: a knock (``bump``) is undone by a reset;
- the ``error`` fault answers ``! Illegal Command``, what a corrupted byte would cause.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass

import numpy as np

from server.sim.backend import Backend
from server.sim.clock import SimClock
from server.sim.emulators import ptu_protocol as proto
from server.sim.emulators.base import SerialEmulator
from server.sim.motion import Axis

ARCSEC_PER_POSITION = 185.1428
HARD_STOP_MARGIN = 30  # positions past the factory limits
SPEED_CEILING = 10000  # the highest upper speed limit PU accepts
RESET_SPEED = 2000.0  # positions/sec while seeking the limit switches
RESET_ACCEL = 8000.0
WAIT_SLICE_S = 0.01  # wall seconds between checks while awaiting motion (keeps halts prompt)


@dataclass
class PtuAxis:
    """One axis: its motor and its settings, all in positions."""

    name: str  # "Pan" or "Tilt"
    axis: Axis
    factory_min: int
    factory_max: int
    user_min: int = 0
    user_max: int = 0
    speed: int = 1000
    accel: int = 2000
    base: int = 100
    lower: int = 10
    upper: int = 6000
    pending: int | None = None  # a slaved-mode target waiting for A
    limits_on: bool = True

    def __post_init__(self) -> None:
        self.user_min, self.user_max = self.factory_min, self.factory_max

    def bounds(self) -> tuple[int, int]:
        """The range a target must fall in (the soft limits, or the hard stops)."""
        if self.limits_on:
            return max(self.factory_min, self.user_min), min(self.factory_max, self.user_max)
        return self.factory_min - HARD_STOP_MARGIN, self.factory_max + HARD_STOP_MARGIN

    def position(self) -> int:
        return round(self.axis.position())

    def start(self, target: float) -> None:
        """Move toward ``target`` (held within the bounds) at the set speed, whose sign
        only matters in velocity mode."""
        low, high = self.bounds()
        self.axis.move_to(min(max(target, low), high), max(abs(self.speed), 1.0), self.accel)

    def stop(self) -> None:
        """Stop at once, on a whole step as a stepper does."""
        self.axis.set_position(round(self.axis.position()))

    def actual_speed(self) -> int:
        """Speed now in positions/sec; nonzero whenever the axis moves (as on the unit,
        whose moves begin at base speed)."""
        if not self.axis.moving():
            return 0
        return max(1, round(abs(self.axis.velocity())))


class PtuEmulator(SerialEmulator):
    name = "ptu"

    def __init__(
        self,
        world: Backend | SimClock,
        seed: int | np.random.SeedSequence = 0,
        *,
        pan_zero_rad: float = 0.0,
        tilt_zero_rad: float = 0.0,
        unit: str | None = None,
    ) -> None:
        super().__init__(world, seed, unit)
        self.resolution_rad = math.radians(ARCSEC_PER_POSITION / 3600.0)
        self._axes = {
            "Pan": PtuAxis("Pan", self.world.joint(f"{self.unit}.pan"), -3090, 3090),
            "Tilt": PtuAxis("Tilt", self.world.joint(f"{self.unit}.tilt"), -907, 604),
        }
        self.pan: Axis = self._axes["Pan"].axis
        self.tilt: Axis = self._axes["Tilt"].axis
        self._zero0 = (pan_zero_rad, tilt_zero_rad)
        self.pan_zero_rad, self.tilt_zero_rad = self._zero0
        self.echo = True
        self.verbose = True
        self.slaved = False
        self.velocity_mode = False

    # -- the world model's view ------------------------------------------------------------

    def pan_rad(self) -> float:
        """True pan angle: the controller's position plus the (unknown) calibration zero."""
        return self.pan.position() * self.resolution_rad + self.pan_zero_rad

    def tilt_rad(self) -> float:
        return self.tilt.position() * self.resolution_rad + self.tilt_zero_rad

    def bump(self, pan_deg: float, tilt_deg: float) -> None:
        """A knock on the head: the true angles shift, the controller does not notice."""
        self.pan_zero_rad += math.radians(pan_deg)
        self.tilt_zero_rad += math.radians(tilt_deg)

    # -- SerialEmulator ---------------------------------------------------------------------

    def split(self, buf: bytearray) -> list[bytes]:
        return proto.split_commands(buf)

    def immediate(self, raw: bytes) -> bool:
        return proto.parse(raw).name in proto.HALTS

    def error_reply(self, raw: bytes) -> bytes | None:
        return proto.format_reply(proto.parse(raw), "! " + proto.ILLEGAL_COMMAND, self.echo)

    async def handle(self, raw: bytes) -> bytes | None:
        cmd = proto.parse(raw)
        echo = self.echo  # the unit echoes as the bytes arrive, before executing
        if cmd.axis is not None:
            body = self._axis_command(self._axes[cmd.axis], cmd)
        elif cmd.name in proto.GLOBAL_COMMANDS:
            if cmd.arg is not None:
                body = "! " + proto.ILLEGAL_ARGUMENT
            else:
                body = await self._global_command(cmd.name)
        else:
            body = "! " + proto.ILLEGAL_COMMAND
        return proto.format_reply(cmd, body, echo)

    # -- per-axis commands --------------------------------------------------------------------

    def _axis_command(self, ax: PtuAxis, cmd: proto.Command) -> str:
        p = cmd.param
        if cmd.arg is None:
            return proto.axis_query_body(p, ax.name, self._axis_value(ax, p), self.verbose)
        if p in proto.QUERY_ONLY_AXIS_PARAMS:
            return "! " + proto.ILLEGAL_ARGUMENT
        value = proto.parse_int(cmd.arg)
        if value is None:
            return "! " + proto.ILLEGAL_ARGUMENT
        if p in ("P", "O"):
            return self._position_command(ax, p, value)
        if p in ("S", "D"):
            return self._speed_command(ax, value + ax.speed if p == "D" else value)
        return self._bound_command(ax, p, value)

    def _axis_value(self, ax: PtuAxis, p: str) -> int | str:
        values: dict[str, int | str] = {
            "P": ax.position(),
            "O": ax.pending if ax.pending is not None else round(ax.axis.target()),
            "S": ax.speed,
            "A": ax.accel,
            "B": ax.base,
            "U": ax.upper,
            "L": ax.lower,
            "D": ax.actual_speed(),
            "N": ax.factory_min,
            "X": ax.factory_max,
            "NU": ax.user_min,
            "XU": ax.user_max,
            "R": f"{ARCSEC_PER_POSITION:.4f}",
        }
        return values[p]

    def _position_command(self, ax: PtuAxis, p: str, value: int) -> str:
        if p == "P":
            target = value
        else:
            target = (ax.pending if ax.pending is not None else ax.position()) + value
        if ax.limits_on:
            low, high = ax.bounds()
            error = proto.limit_error(ax.name, target, low, high)
            if error:
                return error
        if self.slaved:
            ax.pending = target
        else:
            ax.start(target)
        return "*"

    def _speed_command(self, ax: PtuAxis, value: int) -> str:
        if self.velocity_mode:
            error = proto.speed_error(ax.name, abs(value), ax.lower, ax.upper)
            if error and value != 0:
                return error
            ax.speed = value
            if value == 0:
                ax.stop()
            else:
                low, high = ax.bounds()
                ax.start(high if value > 0 else low)
            return "*"
        error = proto.speed_error(ax.name, value, ax.lower, ax.upper)
        if error:
            return error
        ax.speed = value
        if ax.axis.moving():  # a new speed applies to the move under way
            ax.start(ax.axis.target())
        return "*"

    def _bound_command(self, ax: PtuAxis, p: str, value: int) -> str:
        if p == "A":
            if value <= 0:
                return "! " + proto.ILLEGAL_ARGUMENT
            ax.accel = value
        elif p == "B":
            error = proto.speed_error(ax.name, value, ax.lower, ax.upper)
            if error:
                return error
            ax.base = value
        elif p == "U":
            error = proto.speed_error(ax.name, value, ax.lower, SPEED_CEILING)
            if error:
                return error
            ax.upper = value
            ax.speed = max(min(ax.speed, value), -value)
        elif p == "L":
            error = proto.speed_error(ax.name, value, 1, ax.upper)
            if error:
                return error
            ax.lower = value
            if not self.velocity_mode:
                ax.speed = max(ax.speed, value)
        else:  # NU, XU: user limits inside the factory ones
            error = proto.limit_error(ax.name, value, ax.factory_min, ax.factory_max)
            if error:
                return error
            if p == "NU":
                ax.user_min = value
            else:
                ax.user_max = value
        return "*"

    # -- global commands ------------------------------------------------------------------------

    async def _global_command(self, name: str) -> str:
        pan, tilt = self._axes["Pan"], self._axes["Tilt"]
        if name in proto.HALTS:
            halted = {"H": (pan, tilt), "HP": (pan,), "HT": (tilt,)}[name]
            for ax in halted:
                ax.stop()
                ax.pending = None
            return "*"
        if name == "A":
            for ax in (pan, tilt):
                if ax.pending is not None:
                    target, ax.pending = ax.pending, None
                    ax.start(target)
            await self._await_stop(pan, tilt)
            return "*"
        if name == "R":
            await self._reset(pan, tilt)
            return proto.RESET_PROGRESS
        return self._settings(name, pan, tilt)

    def _settings(self, name: str, pan: PtuAxis, tilt: PtuAxis) -> str:
        if name in ("I", "S"):
            self.slaved = name == "S"
        elif name in ("LE", "LD"):
            pan.limits_on = tilt.limits_on = name == "LE"
        elif name in ("CI", "CV"):
            self.velocity_mode = name == "CV"
            for ax in (pan, tilt):
                ax.stop()
                if not self.velocity_mode:
                    ax.speed = min(max(abs(ax.speed), ax.lower), ax.upper)
        elif name in ("EE", "ED"):
            self.echo = name == "EE"
        elif name in ("FT", "FV"):
            self.verbose = name == "FV"
        elif name == "E":
            return "* Echoing " + ("ON" if self.echo else "OFF")
        elif name == "F":
            return "* ASCII " + ("verbose" if self.verbose else "terse") + " mode"
        elif name == "L":
            if pan.limits_on:
                return "* Limit bounds are ENABLED (soft limits enabled)"
            return "* Limit bounds are DISABLED (hard limits only: use care)"
        elif name == "C":
            mode = "Pure Velocity" if self.velocity_mode else "Independent"
            return f"* {mode} speed control mode"
        elif name == "V":
            return "* " + proto.VERSION
        return "*"

    async def _await_stop(self, *axes: PtuAxis) -> None:
        """Wait until the axes stop, in short slices so that a halt ends the wait at once."""
        while any(ax.axis.moving() for ax in axes):
            remaining = max(ax.axis.remaining() for ax in axes)
            wall = self.clock.wall_seconds(remaining)
            await asyncio.sleep(min(wall, WAIT_SLICE_S) if math.isfinite(wall) else 0.0)

    async def _reset(self, *axes: PtuAxis) -> None:
        for ax in axes:
            ax.pending = None
            ax.stop()
        for ax in reversed(axes):  # tilt first, as the unit's "!T!T!P!P" tells
            for stop in (ax.factory_max, ax.factory_min, 0):
                ax.axis.move_to(stop, RESET_SPEED, RESET_ACCEL)
                await self._await_stop(ax)
            ax.axis.set_position(0)
        self.pan_zero_rad, self.tilt_zero_rad = self._zero0
