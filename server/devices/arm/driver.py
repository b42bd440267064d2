"""Driver of the arm through its Mitsubishi Movemaster EX drive unit.

Every exchange is a motion command (which the unit never answers) followed by ``ER``: the
unit answers ``ER`` only once everything before it has finished, so the reply both marks
the end of the motion and tells whether it worked. ``WH`` then refreshes the pose. One
lock holds the whole exchange, so that a poll's ``WH`` never queues behind a motion (it
would wait out the move and time out).

Errors: a non-zero ``ER`` raises ``DeviceReportedError`` (the fault latches); ``reset()``
sends ``RS`` to clear the unit's error state. The halt is the ``HL`` extension, written
ahead of anything in flight; it leaves the unit in error state 1, which the driver clears
with ``RS`` before its next motion (it knows the state is its own halt's). A move the halt
cut short fails with ``DeviceReportedError``.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import re
from typing import Any

import numpy as np

from server.devices.arm.base import ArmBase
from server.devices.arm.config import ArmConfig
from server.devices.arm.kinematics import in_workspace
from server.devices.base import CommandResult
from server.devices.errors import (
    DeviceError,
    DeviceReportedError,
    LimitError,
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
    def __init__(self, config: ArmConfig, bus: EventBus | None = None) -> None:
        super().__init__(config.name, bus, config.poll_interval_s)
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
            await self._send(b"NT")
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
        if self.connected and not self._io.locked():
            # RS, then ER to prove the link: after a drop noticed only by a motion, the
            # device still counts as connected, and a reset must not skip the re-homing.
            try:
                async with self._io:
                    await self._clear_pending_error()
                    await self._error_state()
            except DeviceError:
                await self._drop()
        await super().reset()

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

    async def move_to(
        self, x: float, y: float, z: float, pitch_deg: float = 0.0, roll_deg: float = 0.0
    ) -> CommandResult:
        requested = dict(zip(_POSE_KEYS, (x, y, z, pitch_deg, roll_deg), strict=True))
        sent = {k: round(float(v), 1) for k, v in requested.items()}
        self._check_workspace(sent)
        cmd = "MP " + ",".join(_fmt(v) for v in sent.values())
        async with self.motion():
            await self._exchange(cmd.encode(), target=sent)
        return CommandResult(requested=requested, sent=sent)

    async def move_by(self, dx: float, dy: float, dz: float) -> CommandResult:
        requested = {"dx_mm": dx, "dy_mm": dy, "dz_mm": dz}
        sent = {k: round(float(v), 1) for k, v in requested.items()}
        self.require_ready()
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
        cmd = "DW " + ",".join(_fmt(v) for v in sent.values())
        async with self.motion():
            await self._exchange(cmd.encode(), target=target)
        return CommandResult(requested=requested, sent=sent)

    async def set_jaw(self, mm: float) -> CommandResult:
        top = self.config.geometry.jaw_max_mm
        if not math.isfinite(mm):
            raise LimitError(f"jaw opening {mm} is not a number")
        value = round(min(max(float(mm), 0.0), top), 1)
        clipped = ["jaw_mm"] if value != round(float(mm), 1) else []
        async with self.motion():
            await self._exchange(f"GW {_fmt(value)}".encode(), jaw=value)
        return CommandResult(requested={"jaw_mm": mm}, sent={"jaw_mm": value}, clipped=clipped)

    async def open_jaw(self) -> CommandResult:
        top = self.config.geometry.jaw_max_mm
        async with self.motion():
            await self._exchange(b"GO", jaw=top)
        return CommandResult(requested={"jaw_mm": top}, sent={"jaw_mm": top})

    async def close_jaw(self) -> CommandResult:
        async with self.motion():
            await self._exchange(b"GC", jaw=0.0)
        return CommandResult(requested={"jaw_mm": 0.0}, sent={"jaw_mm": 0.0})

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
        target: dict[str, float] | None = None,
        jaw: float | None = None,
    ) -> None:
        """Send a motion command, wait for it through ER, refresh the pose."""
        async with self._io:
            await self._clear_pending_error()
            halts = self._halts
            await self._send(cmd)
            if jaw is not None:
                self._jaw_mm = jaw  # commanded, whether or not an object stops the jaws
            try:
                await self._check_error(self.config.move_timeout_s, cmd.decode())
            except DeviceReportedError as e:
                if self._halts != halts:
                    raise DeviceReportedError(f"{cmd.decode()} cut short by a halt") from e
                raise
            await self._where()
        if target is not None:
            self._check_arrival(cmd, target)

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

    async def _send(self, cmd: bytes) -> None:
        await self.line.transact(cmd + b"\r", None)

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
