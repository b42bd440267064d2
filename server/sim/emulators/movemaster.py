"""Byte-level emulator of the arm's Mitsubishi Movemaster EX drive unit (9600 baud, CR).

Commands (framing and formats in ``movemaster_protocol``):

- ``NT`` nest/home: runs the joints to their origin switches and then to the home pose
  (P at 250, 0, 200 mm, pitch 0, roll 0, on encoder counts). Required after power-up and
  after every dropped connection (the emulator treats a drop as a power cycle); any arm
  motion before it sets error mode II.
- ``SP n`` speed level 0-9: every joint runs at ``(n + 1) / 10`` of its top speed
  (base 120, shoulder 72, elbow 109, wrist pitch 100, roll 163 °/s, RV-M1-like), with
  0.15 s ramps. Power-up level 4. A move is joint-interpolated, as the EX's MP is: all
  joints start and stop together, the slowest sets the time, and P's path between the
  ends is not straight (a 100 mm move near the table dips up to ~5 mm below its lower
  end, a 200 mm one ~20 mm).
- ``MP x,y,z[,p[,r]]`` move P to a pose (mm, degrees); ``DW dx,dy,dz`` move by a Cartesian
  offset from where the controller thinks P is (pitch and roll kept); ``MJ d1[,..,d5]``
  turn the joints by these angles (degrees).
- ``GO`` / ``GC`` open fully (32 mm) / close; ``GW w`` (extension of the motorised gripper)
  set the opening to ``w`` mm, 0-32. The jaws run at 40 mm/s and stop early on an object
  (where the world decides). Jaw commands work before ``NT``: the gripper needs no origin.
- ``WH`` replies the pose the controller computes (nominal FK of the encoder counts),
  ``ER`` the error state, ``RS`` clears it.
- ``HL`` (extension, executed on arrival ahead of the queue): emergency stop. A real
  Movemaster stops on its STOP input or the teaching box's emergency button, not on a
  serial command; this extension stands for that line. It stops every joint and the jaws
  where they are, discards queued motion commands (queries, RS and SP stay queued) and
  sets error state 1 (a stop counts as the hardware class here).

Error states (``ER``), after the EX manual's two error modes: ``1`` is error mode I, the
hardware class (on a real unit a servo, encoder or stop-input fault, which cuts servo
power); here only the halt sets it. ``2`` is error mode II, the command class: an
unknown or malformed command, a parameter out of range, a target outside the arm's reach,
joint limits or the workspace (table clearance), or arm motion before ``NT``. While the
state is not 0 motion commands are ignored; ``RS`` clears either state (a real unit may
need its reset switch or a power cycle after a genuine hardware fault).

Motion commands reply nothing. Commands run one at a time in arrival order and a motion
command finishes before the next one starts, so the reply to ``ER`` or ``WH`` comes only
after everything sent before it has finished: that is how a client waits.
"""

from __future__ import annotations

import asyncio
import contextlib
import math

import numpy as np

from server.devices.arm.kinematics import (
    ArmGeometry,
    Workspace,
    fk,
    ik,
    in_workspace,
    joints_within_limits,
)
from server.sim.arm import ArmPlay, ArmTruth, GripperPose
from server.sim.backend import Backend
from server.sim.clock import SimClock
from server.sim.emulators import movemaster_protocol as proto
from server.sim.emulators.base import SerialEmulator
from server.sim.motion import Axis, Move

MAX_JOINT_SPEED_DEG_S = (120.0, 72.0, 109.0, 100.0, 163.0)
RAMP_S = 0.15  # every joint reaches its speed in this time, so interpolated joints stay in step
POWER_UP_SPEED = 4
JAW_SPEED_MM_S = 40.0
HOME_POSE_MM = (250.0, 0.0, 200.0)
NT_SEARCH_S = 2.0  # the run to the origin switches before the move home
NT_SPEED_LEVEL = 4


class MovemasterEmulator(SerialEmulator):
    name = "movemaster"

    def __init__(
        self,
        world: Backend | SimClock,
        seed: int | np.random.SeedSequence = 0,
        *,
        geometry: ArmGeometry | None = None,
        kin_error_scale: float = 1.0,
        quantise: bool = True,
        unit: str | None = None,
        play: ArmPlay | None = None,
    ) -> None:
        link_seed, arm_seed = _seeds(seed)
        super().__init__(world, link_seed, unit)
        self.geometry = geometry if geometry is not None else ArmGeometry()
        self.workspace = Workspace()
        self.truth = ArmTruth(self.geometry, arm_seed, kin_error_scale, quantise)
        self.play = play
        """Repeatability and backlash (None: every move lands where its counts say)."""
        home = ik(self.geometry, *HOME_POSE_MM, 0.0, 0.0)
        assert home is not None, "home pose must be reachable"
        self.home_joints = self.truth.quantise(home)
        # Power-up: the arm rests where it was parked, at home, jaws open.
        self._joints = [
            self.world.joint(f"{self.unit}.j{i + 1}", float(q))
            for i, q in enumerate(self.home_joints)
        ]
        self._jaw = self.world.joint(f"{self.unit}.jaw", self.geometry.jaw_max_mm)
        # The world places the gripper with the arm's true geometry (ArmTruth).
        self.world.attach_gripper(self._joints, self._jaw, self.truth.gripper_pose)
        self.speed_level = POWER_UP_SPEED
        self.error_state = 0
        self.error_reason = ""
        self.homed = False
        self.last_motion_s = 0.0
        """Device seconds the last planned motion takes (diagnostics and tests)."""
        self._halt_evt = asyncio.Event()

    # -- what the world reads ------------------------------------------------------------

    def joint_angles(self) -> np.ndarray:
        """Encoder angles now (rad), moving."""
        return np.array([a.position() for a in self._joints])

    def gripper_pose(self) -> GripperPose:
        """The true gripper now, moving."""
        return self.truth.gripper_pose(self.joint_angles(), self._jaw.position())

    def reported_pose(self) -> np.ndarray:
        """What WH would say now: (x, y, z mm, pitch, roll rad), before its rounding."""
        return self.truth.reported_pose(self.joint_angles())

    @property
    def jaw_opening_mm(self) -> float:
        return self._jaw.position()

    @property
    def moving(self) -> bool:
        return any(a.moving() for a in self._joints) or self._jaw.moving()

    # -- protocol ---------------------------------------------------------------------------

    def split(self, buf: bytearray) -> list[bytes]:
        return proto.split_commands(buf)

    def immediate(self, raw: bytes) -> bool:
        return proto.mnemonic(raw) == "HL"

    def error_reply(self, raw: bytes) -> bytes | None:
        # The EX has no error message: a rejected command shows as error mode II, and a
        # query answers with that error code instead of its result.
        self._set_error(2, "command rejected (error fault)")
        return proto.format_error(2) if proto.mnemonic(raw) in proto.QUERIES else None

    def on_disconnect(self) -> None:
        # A dropped link is a power cycle: servos off (brakes hold), origin and error lost.
        self._stop_all(snap=False)
        self.error_state = 0
        self.error_reason = ""
        self.homed = False
        self.speed_level = POWER_UP_SPEED

    async def handle(self, raw: bytes) -> bytes | None:
        try:
            cmd = proto.parse(raw)
        except proto.CommandError as e:
            self._set_error(2, str(e))
            return None
        name, args = cmd.name, cmd.args
        if name == "ER":
            return proto.format_error(self.error_state)
        if name == "WH":
            return self._where()
        if name == "RS":
            self.error_state, self.error_reason = 0, ""
        elif name == "HL":
            self._halt()
        elif name == "SP":
            if args[0] != int(args[0]) or not 0 <= args[0] <= 9:
                self._set_error(2, f"speed {args[0]} outside 0-9")
            else:
                self.speed_level = int(args[0])
        elif self.error_state == 0:  # motion; ignored in error state until RS
            self._halt_evt = asyncio.Event()
            await self._motion(name, args)
        return None

    def _where(self) -> bytes:
        p = self.reported_pose()
        return proto.format_where((p[0], p[1], p[2], math.degrees(p[3]), math.degrees(p[4])))

    async def _motion(self, name: str, args: tuple[float, ...]) -> None:
        if name == "GO":
            await self._move_jaw(self.geometry.jaw_max_mm)
        elif name == "GC":
            await self._move_jaw(0.0)
        elif name == "GW":
            if not 0.0 <= args[0] <= self.geometry.jaw_max_mm:
                self._set_error(2, f"jaw opening {args[0]} outside 0-{self.geometry.jaw_max_mm}")
            else:
                await self._move_jaw(args[0])
        elif name == "NT":
            if await self._pause(NT_SEARCH_S):
                ok = await self._move_joints(self.home_joints, (NT_SPEED_LEVEL + 1) / 10)
                self.homed = self.homed or ok
        elif not self.homed:
            self._set_error(2, f"{name} before NT")
        elif name == "MP":
            cur = self.reported_pose()
            pitch = math.radians(args[3]) if len(args) > 3 else cur[3]
            roll = math.radians(args[4]) if len(args) > 4 else cur[4]
            await self._move_pose(np.array([args[0], args[1], args[2], pitch, roll]))
        elif name == "DW":
            cur = self.reported_pose()
            await self._move_pose(cur + np.array([args[0], args[1], args[2], 0.0, 0.0]))
        elif name == "MJ":
            delta = np.zeros(5)
            delta[: len(args)] = np.radians(args)
            await self._move_to_joints(self.truth.quantise(self.joint_angles() + delta))

    async def _move_pose(self, pose: np.ndarray) -> None:
        ok, why = in_workspace(self.geometry, pose, self.workspace)
        joints = ik(self.geometry, *pose) if ok else None
        if joints is None:
            self._set_error(2, f"target outside the workspace: {why}")
            return
        await self._move_to_joints(self._quantise_inside(joints))

    async def _move_to_joints(self, target: np.ndarray) -> None:
        ok, why = joints_within_limits(self.geometry, target)
        if ok:
            ok, why = self.workspace.check(*fk(self.geometry, target)[:3])
        if not ok:
            self._set_error(2, f"target outside the workspace: {why}")
            return
        await self._move_joints(target, (self.speed_level + 1) / 10)

    def _quantise_inside(self, joints: np.ndarray) -> np.ndarray:
        """Nearest counts, stepping one count inward where rounding crosses a limit."""
        q = self.truth.quantise(joints)
        lower, upper = self.geometry.limits_rad()
        step = self.truth.step_rad if self.truth.quantising else 0.0
        q = np.where(q > upper, q - step, q)
        return np.where(q < lower, q + step, q)

    # -- motion ------------------------------------------------------------------------------

    async def _move_joints(self, target: np.ndarray, factor: float) -> bool:
        """Joint-interpolated move; False when a halt cut it short."""
        start = self.joint_angles()
        dist = np.abs(np.asarray(target) - start)
        vmax = np.radians(MAX_JOINT_SPEED_DEG_S) * factor
        t = float(np.max(dist / vmax))
        if t <= 0:
            self.last_motion_s = 0.0
            return True
        moves = []
        for axis, goal, d in zip(self._joints, target, dist, strict=True):
            if d > 0:
                v = float(d) / t
                moves.append(Move(axis, float(goal), v, v / RAMP_S))
        if self.play is not None and self.play.active:
            self.truth.play_rad = self.play.offsets(start, np.asarray(target, float))
        self.world.move(moves)
        # The ramps make every joint's trapezoid the same shape (see RAMP_S).
        self.last_motion_s = t + RAMP_S if t >= RAMP_S else 2 * math.sqrt(t * RAMP_S)
        return await self._wait(self._joints)

    async def _move_jaw(self, target: float) -> bool:
        # The world decides where closing jaws stop (on an object, or not at all).
        self._jaw.move_to(target, JAW_SPEED_MM_S)
        self.last_motion_s = self._jaw.move.duration()
        return await self._wait([self._jaw])

    async def _wait(self, axes: list[Axis]) -> bool:
        """Wait for the axes to stop; a halt ends the wait at once (returns False)."""
        evt = self._halt_evt
        while not evt.is_set():
            remaining = max(a.remaining() for a in axes)
            if remaining <= 0:
                return True
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(evt.wait(), self.clock.wall_seconds(remaining))
        return False

    async def _pause(self, device_s: float) -> bool:
        """A motionless wait (the origin search); False when halted meanwhile."""
        evt = self._halt_evt
        wall = self.clock.wall_seconds(device_s)
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(evt.wait(), wall if math.isfinite(wall) else 0.0)
        return not evt.is_set()

    def _halt(self) -> None:
        self._stop_all(snap=True)
        kept = []
        while not self._commands.empty():
            raw = self._commands.get_nowait()
            if proto.mnemonic(raw) not in proto.MOTION:
                kept.append(raw)
        for raw in kept:
            self._commands.put_nowait(raw)
        self._set_error(1, "halted (emergency stop)")

    def _stop_all(self, snap: bool) -> None:
        for axis in self._joints:
            axis.halt()
            if snap and self.truth.quantising:  # a servo holds on an encoder count
                axis.set_position(float(self.truth.quantise(np.array([axis.position()]))[0]))
        self._jaw.halt()
        self._halt_evt.set()

    def _set_error(self, state: int, reason: str) -> None:
        # The first error stays until RS, except that a hardware-class error overrides.
        if self.error_state == 0 or state == 1:
            self.error_state, self.error_reason = state, reason


def _seeds(seed: int | np.random.SeedSequence) -> tuple[np.random.SeedSequence, ...]:
    """One generator's seed for the link (its garbage bytes), one for the arm's errors."""
    ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
    link, arm = ss.spawn(2)
    return link, arm
