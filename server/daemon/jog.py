"""The operator's commands beside the control loops: jog each device, stop, reset, home.

Units at this edge are the API's: degrees and millimetres. Every jog returns the driver's
``CommandResult`` (a pan-tilt unit's converted to degrees). A target the driver refuses
raises ``LimitError`` before anything is sent; one the driver clips comes back clipped.
Jogs and homing are refused while a grasp runs: the grasp would learn from a motion it
did not command.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import math
from typing import Any

from server.daemon.control import ControlService, GraspBusy
from server.daemon.supervisor import Supervisor
from server.devices import names
from server.devices.arm.base import ArmBase
from server.devices.base import CommandResult
from server.devices.errors import NotReady
from server.devices.ptu.base import PanTiltBase
from server.devices.stand.base import StandBase

log = logging.getLogger("graspd.operator")

HOME_REPLY_S = 0.2
"""How long ``home`` waits before answering that homing goes on: refusals come at once."""


class OperatorBusy(Exception):
    """Another operator command (homing) is still running."""


def _degrees(result: CommandResult) -> CommandResult:
    def conv(values: dict[str, float]) -> dict[str, float]:
        return {k.removesuffix("_rad") + "_deg": math.degrees(v) for k, v in values.items()}

    clipped = [c.removesuffix("_rad") + "_deg" for c in result.clipped]
    return dataclasses.replace(
        result, requested=conv(result.requested), sent=conv(result.sent), clipped=clipped
    )


class Operator:
    def __init__(self, supervisor: Supervisor, control: ControlService) -> None:
        self.supervisor = supervisor
        self.control = control
        self._holding_vergence = False
        self._home_task: asyncio.Task[None] | None = None

    @property
    def homing(self) -> bool:
        return self._home_task is not None and not self._home_task.done()

    def _ptu(self, side: str) -> PanTiltBase:
        return self.supervisor.device(names.ptu(side), PanTiltBase)

    def _stand(self) -> StandBase:
        return self.supervisor.device(names.STAND, StandBase)

    def _arm(self) -> ArmBase:
        return self.supervisor.device(names.ARM, ArmBase)

    def _idle(self) -> None:
        running = self.control.running
        if running is not None:
            raise GraspBusy(f"grasp {running.id} is running: cancel it first")
        if self.homing:
            raise OperatorBusy("homing is under way")

    # -- jog ---------------------------------------------------------------------------------

    async def ptu_move(
        self, side: str, pan_deg: float | None, tilt_deg: float | None, *, relative: bool
    ) -> CommandResult:
        """Absolute: a missing axis stays where it is; relative: offsets (missing: 0).

        ``requested`` and ``sent`` hold the absolute targets in degrees."""
        ptu = self._ptu(side)
        self._idle()
        if relative:
            result = await ptu.move_by(math.radians(pan_deg or 0.0), math.radians(tilt_deg or 0.0))
            return _degrees(result)
        pan, tilt = ptu.angles()
        if (pan_deg is None and math.isnan(pan)) or (tilt_deg is None and math.isnan(tilt)):
            raise NotReady(f"{ptu.name} has not reported its angles yet")
        target_pan = pan if pan_deg is None else math.radians(pan_deg)
        target_tilt = tilt if tilt_deg is None else math.radians(tilt_deg)
        return _degrees(await ptu.move_to(target_pan, target_tilt))

    async def stand_move(self, axes: dict[str, float], *, relative: bool) -> CommandResult:
        """``axes``: some of ``left_mm``, ``right_mm``, ``height_mm``."""
        stand = self._stand()
        self._idle()
        if relative:
            return await stand.move_by(**axes)
        return await stand.move_to(**axes)

    async def arm_move_to(
        self, x: float, y: float, z: float, pitch_deg: float | None, roll_deg: float | None
    ) -> CommandResult:
        """Pitch and roll left out keep the arm's present ones."""
        arm = self._arm()
        self._idle()
        pose = arm.pose()
        pitch = pitch_deg if pitch_deg is not None else pose["pitch_deg"] or 0.0
        roll = roll_deg if roll_deg is not None else pose["roll_deg"] or 0.0
        return await arm.move_to(x, y, z, pitch, roll)

    async def arm_move_by(self, dx: float, dy: float, dz: float) -> CommandResult:
        arm = self._arm()
        self._idle()
        return await arm.move_by(dx, dy, dz)

    async def jaw(self, action: str, mm: float | None = None) -> CommandResult:
        """``action``: ``set`` (to ``mm``), ``open`` or ``close``."""
        arm = self._arm()
        self._idle()
        if action == "open":
            return await arm.open_jaw()
        if action == "close":
            return await arm.close_jaw()
        assert mm is not None
        return await arm.set_jaw(mm)

    # -- safety ------------------------------------------------------------------------------

    async def stop(self, reason: str) -> bool:
        """Emergency stop: latch and halt every device at once, cancel the grasp and homing,
        hold vergence until ``reset``. Returns whether a grasp was cancelled."""
        with contextlib.suppress(NotReady):
            if not self._holding_vergence:
                self.control.vergence.hold()
                self._holding_vergence = True
        if self._home_task is not None:
            self._home_task.cancel()
        # The latch comes first (emergency_stop's first step, before it awaits anything);
        # the grasp is cancelled beside the halts, not after them.
        _, cancelled = await asyncio.gather(
            self.supervisor.emergency_stop(reason), self.control.cancel(f"emergency stop: {reason}")
        )
        return cancelled

    async def reset(self) -> None:
        await self.supervisor.reset()
        if self._holding_vergence:
            self.control.vergence.release()
            self._holding_vergence = False

    async def home(self) -> bool:
        """Home every moving device again; True if done within ``HOME_REPLY_S``, False if it
        goes on in the background. Refusals (e-stop, a fault) raise at once."""
        self._idle()
        task = asyncio.create_task(self.supervisor.home(), name="operator-home")
        task.add_done_callback(_log_home)
        self._home_task = task
        done, _ = await asyncio.wait({task}, timeout=HOME_REPLY_S)
        if done:
            task.result()
            return True
        return False

    def status(self) -> dict[str, Any]:
        return {"homing": self.homing, "vergence_held": self._holding_vergence}


def _log_home(task: asyncio.Task[None]) -> None:
    if task.cancelled():
        log.info("event=home_cancelled")
    elif (e := task.exception()) is not None:
        log.warning("event=home_failed error=%s", str(e))
