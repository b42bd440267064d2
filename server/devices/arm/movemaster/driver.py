"""Driver of the arm through its Mitsubishi Movemaster EX drive unit.

Every exchange is a motion command (which the unit never answers) followed by ``ER``: the
unit answers ``ER`` only once everything before it has finished, so the reply both marks
the end of the motion and tells whether it worked. ``WH`` then refreshes the pose. One
lock holds the whole exchange, so that a poll's ``WH`` never queues behind a motion (it
would wait out the move and time out).

Errors: a non-zero ``ER`` raises ``DeviceReportedError`` (the fault latches); ``reset()``
sends ``RS`` to clear the unit's error state. The halt is the ``HL`` extension, written
ahead of anything in flight; it leaves the unit in error state 1, and nothing but an
explicit reset (``reset``, or the controlled stop's ``_recover``, or homing) clears it: a
motion command finding the halt uncleared is dropped, never sent after an ``RS`` of its
own. A move the halt cut short returns ``interrupted`` with the pose where it stopped.

A relative move (``DW``) is resolved to its absolute target under the exchange's lock, from
the pose the previous exchange ended with, and that target is checked against the
workspace there: two moves given at once are checked one after the other, never both
against the same pose.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import re
from typing import Any

import numpy as np

from server.devices.arm.base import ArmBase
from server.devices.arm.kinematics import in_workspace
from server.devices.arm.movemaster.config import ArmConfig
from server.devices.arm.movemaster.search import search_poses
from server.devices.base import CommandResult, Gate
from server.devices.errors import (
    DeviceError,
    DeviceReportedError,
    LimitError,
    MotionDropped,
    NotReady,
    ProtocolError,
)
from server.devices.events import EventBus
from server.devices.serial_line import SerialLine, read_line

# WH fields as the unit prints them (``+250.0``); public clients of real EX units also
# restore a missing leading zero (``+.5``), so that form is accepted too.
_NUMBER = r"\s*[+-]?(?:\d+(?:\.\d*)?|\.\d+)\s*"
_WHERE = re.compile(rf"^{_NUMBER}(?:,{_NUMBER}){{4}}$")
_ERROR = re.compile(r"^\s*([0-9])\s*$")
_ERROR_MEANING = {
    1: "error mode I (hardware or emergency stop)",
    2: "error mode II (command or position error: outside the arm's range, or not homed)",
}
_POSE_KEYS = ("x_mm", "y_mm", "z_mm", "pitch_deg", "roll_deg")


def _fmt(v: float) -> str:
    r = round(float(v), 1)
    return f"{r + 0.0:.1f}"  # + 0.0 turns -0.0 into 0.0


class MovemasterArm(ArmBase):
    def __init__(self, name: str, config: ArmConfig, bus: EventBus | None = None) -> None:
        super().__init__(name, bus, config.poll_interval_s)
        self.config = config
        self.line = SerialLine(config.serial)
        self._io = asyncio.Lock()
        self._pose: tuple[float, float, float, float, float] | None = None
        self._jaw_mm: float | None = None
        self._rs_pending = False
        self._halts = 0  # counts halts, so a move can tell that one cut it short

    # -- Device ------------------------------------------------------------------------------

    async def _connect(self) -> None:
        await self.line.open()
        # The unit has no identification query: a well-formed ER proves it is there.
        async with self._io:
            await self._error_state()

    async def _disconnect(self) -> None:
        # close() halts first; clear that halt's error state on the way out, or the next
        # session's NT would be ignored and its homing fail with ER 1.
        if self._rs_pending and self.line.connected and not self._io.locked():
            with contextlib.suppress(DeviceError, OSError, TimeoutError):
                await asyncio.wait_for(self._send(b"RS"), 0.5)
                self._rs_pending = False
        await self.line.close()

    async def _home(self) -> None:
        async with self._io:
            await self._clear_pending_error()
            await self._send(b"NT", self.homing_gate)
            await self._check_error(self.config.move_timeout_s, "NT (homing)")
            await self._send(f"SP {self.config.speed}".encode())
            await self._check_error(self.config.timeout_s, f"SP {self.config.speed}")
            await self._where()

    async def _poll(self) -> bool:
        if self._io.locked():  # an exchange (a move) is in flight
            return True
        async with self._io:
            await self._where()
        return False

    async def _halt(self) -> None:
        self._halts += 1
        self._rs_pending = True
        self.line.send_urgent(b"HL\r")

    async def reset(self) -> None:
        self._rs_pending = True
        if self.connected:
            # RS, then ER to prove the link: after a drop noticed only by a motion, the
            # device still counts as connected, and a reset must not skip the re-homing.
            # It waits its turn: an exchange in flight ends soon (the halt cut it short,
            # and whatever was queued behind it is dropped at the gate).
            try:
                async with asyncio.timeout(self.config.move_timeout_s + self.config.timeout_s):
                    async with self._io:
                        await self._clear_pending_error()
                        await self._error_state()
            except (DeviceError, TimeoutError):
                await self._drop()
        await super().reset()

    async def _recover(self) -> None:
        async with self._io:
            await self._clear_pending_error()
            await self._check_error(self.config.timeout_s, "RS after a stop")
            await self._where()

    def position(self) -> dict[str, Any]:
        return {**self.pose(), "jaw_mm": self._jaw_mm}

    def info(self) -> dict[str, Any]:
        g, w = self.config.geometry, self.config.workspace
        return {
            "protocol": "Mitsubishi Movemaster EX",
            "speed": self.config.speed,
            "jaw_range_mm": [0.0, g.jaw_max_mm],
            "stripe_length_mm": g.stripe_length_mm,
            "full_stretch_mm": g.full_stretch_mm,
            "workspace": {
                "z_mm": [w.z_min_mm, w.z_max_mm],
                "radius_mm": [w.r_min_mm, w.r_max_mm],
                "yaw_max_deg": w.yaw_max_deg,
            },
        }

    # -- ArmBase -------------------------------------------------------------------------------

    def pose(self) -> dict[str, float | None]:
        if self._pose is None:
            return dict.fromkeys(_POSE_KEYS)
        return dict(zip(_POSE_KEYS, self._pose, strict=True))

    @property
    def jaw_mm(self) -> float | None:
        return self._jaw_mm

    @property
    def jaw_range_mm(self) -> tuple[float, float]:
        return (0.0, self.config.geometry.jaw_max_mm)

    def gripper_yaw_rad(self) -> float | None:
        # The wrist pitches and rolls but cannot yaw: the gripper points along the base's
        # heading, radially from the base axis.
        return None if self._pose is None else math.atan2(self._pose[1], self._pose[0])

    def search_poses(self) -> list[tuple[float, float, float]]:
        return search_poses(self.config.workspace)

    async def move_to(
        self, x: float, y: float, z: float, pitch_deg: float = 0.0, roll_deg: float = 0.0
    ) -> CommandResult:
        requested = dict(zip(_POSE_KEYS, (x, y, z, pitch_deg, roll_deg), strict=True))
        sent = {k: round(float(v), 1) for k, v in requested.items()}
        self._check_workspace(sent)
        cmd = "MP " + ",".join(_fmt(v) for v in sent.values())
        async with self.motion() as gate, self._io:
            interrupted = await self._exchange(cmd.encode(), gate, target=sent)
        return self._result(requested, sent, interrupted)

    async def move_by(self, dx: float, dy: float, dz: float) -> CommandResult:
        requested = {"dx_mm": dx, "dy_mm": dy, "dz_mm": dz}
        sent = {k: round(float(v), 1) for k, v in requested.items()}
        if not all(math.isfinite(v) for v in sent.values()):
            raise LimitError(f"{self.name}: offsets must be finite numbers")
        cmd = "DW " + ",".join(_fmt(v) for v in sent.values())
        async with self.motion() as gate, self._io:
            # Resolved here, under the lock: the previous exchange has ended with its WH.
            if self._pose is None:
                raise NotReady(f"{self.name}: no reported pose yet to move from")
            x, y, z, pitch, roll = self._pose
            target = {
                "x_mm": x + sent["dx_mm"],
                "y_mm": y + sent["dy_mm"],
                "z_mm": z + sent["dz_mm"],
                "pitch_deg": pitch,
                "roll_deg": roll,
            }
            self._check_workspace(target)
            interrupted = await self._exchange(cmd.encode(), gate, target=target)
        return self._result(requested, sent, interrupted)

    async def set_jaw(self, mm: float) -> CommandResult:
        top = self.config.geometry.jaw_max_mm
        if not math.isfinite(mm):
            raise LimitError(f"jaw opening {mm} is not a number")
        value = round(min(max(float(mm), 0.0), top), 1)
        clipped = ["jaw_mm"] if value != round(float(mm), 1) else []
        async with self.motion() as gate, self._io:
            interrupted = await self._exchange(f"GW {_fmt(value)}".encode(), gate, jaw=value)
        return self._result({"jaw_mm": mm}, {"jaw_mm": value}, interrupted, clipped)

    async def open_jaw(self) -> CommandResult:
        top = self.config.geometry.jaw_max_mm
        async with self.motion() as gate, self._io:
            interrupted = await self._exchange(b"GO", gate, jaw=top)
        return self._result({"jaw_mm": top}, {"jaw_mm": top}, interrupted)

    async def close_jaw(self) -> CommandResult:
        async with self.motion() as gate, self._io:
            interrupted = await self._exchange(b"GC", gate, jaw=0.0)
        return self._result({"jaw_mm": 0.0}, {"jaw_mm": 0.0}, interrupted)

    @property
    def floor_mm(self) -> float:
        return self.config.workspace.z_min_mm

    def _check_target(self, target: dict[str, float]) -> None:
        self._check_workspace(target)

    # -- the exchanges ------------------------------------------------------------------------

    def _check_workspace(self, target: dict[str, float]) -> None:
        pose = np.array(
            [
                target["x_mm"],
                target["y_mm"],
                target["z_mm"],
                math.radians(target["pitch_deg"]),
                math.radians(target["roll_deg"]),
            ]
        )
        ok, why = in_workspace(self.config.geometry, pose, self.config.workspace)
        if not ok:
            raise LimitError(f"{self.name}: target outside the workspace: {why}")

    async def _exchange(
        self,
        cmd: bytes,
        gate: Gate,
        target: dict[str, float] | None = None,
        jaw: float | None = None,
    ) -> bool:
        """Send a motion command (``_io`` held), wait for it through ER, refresh the pose;
        True if a halt cut it short."""
        if self._rs_pending:
            # The unit is still in its halt's error state; only a reset may clear it.
            raise MotionDropped(f"{self.name}: command dropped: halted, not reset since")
        halts = self._halts
        await self._send(cmd, gate)
        if jaw is not None:
            self._jaw_mm = jaw  # commanded, whether or not an object stops the jaws
        try:
            await self._check_error(self.config.move_timeout_s, cmd.decode())
        except DeviceReportedError:
            if self._halts == halts:
                raise
            await self._where()  # stopped where the halt caught it
            return True
        await self._where()
        if self._halts != halts:  # the halt came as the move ended
            return True
        if target is not None:
            self._check_arrival(cmd, target)
        return False

    def _check_arrival(self, cmd: bytes, target: dict[str, float]) -> None:
        # The unit does not acknowledge motion, so a command lost on the line (or
        # swallowed) shows only as an arm that stayed where it was.
        assert self._pose is not None
        want = np.array([target["x_mm"], target["y_mm"], target["z_mm"]])
        off = float(np.linalg.norm(np.array(self._pose[:3]) - want))
        if off > self.config.arrival_tolerance_mm:
            raise DeviceError(
                f"{cmd.decode()}: the arm reports {self._pose[:3]}, {off:.1f} mm from the "
                "target; the command was lost"
            )

    async def _send(self, cmd: bytes, gate: Gate | None = None) -> None:
        await self.line.transact(cmd + b"\r", None, gate=gate.check if gate else None)

    async def _clear_pending_error(self) -> None:
        if self._rs_pending:
            await self._send(b"RS")
            self._rs_pending = False

    async def _error_state(self, timeout: float | None = None) -> int:
        reply = await self.line.transact(
            b"ER\r", read_line(), timeout if timeout is not None else self.config.timeout_s
        )
        assert reply is not None
        m = _ERROR.match(reply.decode("ascii", errors="replace"))
        if m is None:
            raise ProtocolError(f"{self.name}: garbled reply to ER: {reply!r}")
        return int(m.group(1))

    async def _check_error(self, timeout: float, what: str) -> None:
        code = await self._error_state(timeout)
        if code != 0:
            meaning = _ERROR_MEANING.get(code, "unknown error")
            raise DeviceReportedError(f"{self.name}: {what}: ER {code}, {meaning}")

    async def _where(self) -> None:
        reply = await self.line.transact(b"WH\r", read_line(), self.config.timeout_s)
        assert reply is not None
        text = reply.decode("ascii", errors="replace")
        m = _ERROR.match(text)
        if m is not None:  # the unit answered with its error code instead of a pose
            raise DeviceReportedError(f"{self.name}: WH refused: ER {m.group(1)}")
        if _WHERE.match(text) is None:
            raise ProtocolError(f"{self.name}: garbled reply to WH: {reply!r}")
        x, y, z, p, r = (float(f) for f in text.split(","))
        if not all(math.isfinite(v) for v in (x, y, z, p, r)):  # 400 digits make an inf
            raise ProtocolError(f"{self.name}: WH reply out of range: {reply!r}")
        self._pose = (x, y, z, p, r)
