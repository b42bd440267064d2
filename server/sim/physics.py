"""The MuJoCo backend: the world's state is a MuJoCo simulation that advances with device time.

The arm's joints follow their commanded profiles (the arm is stiff and servoed); the hand
is welded to a mocap body put, every physics step, where the arm's true kinematics put P at
that instant, so a jaw that sweeps through an object's place pushes it. The jaws are
position servos with a force limit driven along the emulator's commanded opening; where
they really are (stopped on an object) is what the arm reports. Objects are free bodies.

Speed: while every object is at rest and the gripper stays well clear of them (or does not
move), nothing can happen, so the world jumps to the end of the interval instead of
stepping. Determinism: physics steps lie on a fixed grid of device time, so how often the
world is looked at does not change what happens.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from server.sim.backend import Backend, Contact, ObjectPose, ObjectStatus, PoseFn
from server.sim.clock import SimClock
from server.sim.mjcf import GRIPPER_GEOMS, MM, SCENE_XML, Built, build
from server.sim.motion import Axis
from server.sim.scene import gripper_rotation

POSE_EVERY = 10
"""Physics steps (20 ms) between two evaluations of the arm's kinematics; the targets are
linear in between (a joint-interpolated path bends by far less than a millimetre there)."""
REACH_MM = (np.array([-57.0, -24.0, -18.0]), np.array([17.0, 24.0, 7.0]))
"""The box round everything of the gripper that takes contacts (palm, jaws at any
opening) in the gripper frame, mm (assets/graspd_rig/gripper.xml)."""
PIVOT_REACH_MM = (np.array([-57.0, -24.0, -18.0]), np.array([17.0, 42.0, 7.0]))
"""The same for the SO-101's pivoting gripper (assets/graspd_rig/so101_gripper.xml): the
moving jaw's tip swings out to 40 mm beyond P across the axis."""
PIVOT_MAX_RAD = 0.7
"""The pivoting jaw's widest angle (its joint's range), 56 mm of arc at its tip."""
MARGIN_MM = 5.0
"""An object whose centre stays further than this from that box, plus its bounding radius
and as far as P moves between two 20 ms samples, touches nothing in between."""
OBSERVE_EVERY = 2
"""Contacts are read every this many steps (4 ms: a touch's time to within that)."""
REST_SPEED = 1e-3
"""An object moving slower than this (m/s, rad/s on every axis) is at rest."""
REST_MAX_S = 2.0
TOPPLED_RAD = math.radians(45.0)
PUSHED_MM = 2.0
PUSHED_RAD = math.radians(10.0)
FALLEN_MM = 5.0
HELD_MIN_OPENING_M = 1e-3
SQUEEZE_COS = math.cos(math.radians(45.0))
"""A jaw squeezes where its contact's normal is within 45° of the jaws' opening direction."""


@dataclass(frozen=True)
class _Pose:
    p: np.ndarray
    """P, m."""
    quat: np.ndarray
    rot: np.ndarray
    half: float
    """The jaw servos' commanded target (``MujocoBackend._jaw_target``)."""


class MujocoBackend(Backend):
    def __init__(self, clock: SimClock, scene: Path = SCENE_XML) -> None:
        super().__init__(clock)
        self.scene = scene
        self._built: Built | None = None
        self._data: mujoco.MjData | None = None
        self._k = 0  # physics steps on the device-time grid
        self._segments: dict[int, _Pose] = {}
        self._steps: tuple[int, np.ndarray, np.ndarray, list[float]] | None = None
        """The current segment's targets, step by step."""
        self._asleep = True
        self._touching: set[tuple[int, int]] = set()  # (gripper geom, object index)
        self._touch: dict[int, Contact] = {}
        self._held: set[int] = set()
        self._released: set[int] = set()
        self._rest: dict[int, np.ndarray] = {}
        self._jaw_q: tuple[int, ...] = (0, 0)  # qpos addresses of the jaws (set by _rebuild)
        self._pivot_mm: float | None = None  # the moving jaw's radius, if it pivots
        self._hand_body = 0

    # -- the model ---------------------------------------------------------------------------

    def _ensure(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        if self._built is None or self._data is None:
            self._rebuild()
        assert self._built is not None and self._data is not None
        return self._built.model, self._data

    def _rebuild(self) -> None:
        old = self._data
        jaws = None if old is None else tuple(float(old.qpos[a]) for a in self._jaw_q)
        self._built = build(self.objects, self.scene, self.gripper_geometry)
        pivot = self.gripper_geometry.pivot_mm
        self._pivot_mm = pivot
        m = self._built.model
        d = mujoco.MjData(m)
        self._data = d
        self._mocap = int(m.body("gripper_target").mocapid[0])
        self._hand_q = int(m.joint("hand").qposadr[0])
        self._hand_v = int(m.joint("hand").dofadr[0])
        self._hand_body = int(m.body("hand").id)
        names = ("jaw_left",) if pivot is not None else ("jaw_left", "jaw_right")
        self._jaw_q = tuple(int(m.joint(n).qposadr[0]) for n in names)
        self._gripper_geoms = {int(m.geom(n).id): n for n in GRIPPER_GEOMS}
        self._jaw_geoms = (int(m.geom("jaw_left").id), int(m.geom("jaw_right").id))
        self._obj_of_geom = {g: i for i, g in enumerate(self._built.object_geoms)}
        self._obj_v = [int(m.jnt_dofadr[m.body_jntadr[b]]) for b in self._built.object_bodies]
        if self._gripper is not None:
            self._place_gripper(self._arm_at(self.t), jaws)
        mujoco.mj_forward(m, d)
        self._touching, self._held, self._released, self._touch = set(), set(), set(), {}
        self._segments.clear()
        self._steps = None
        # The operator sets the objects down and lets go: they settle onto their supports.
        for _ in range(100):
            mujoco.mj_step(m, d)
        self._rest = {i: self.object_pose(i).base_mm for i in range(len(self.objects))}
        self._asleep = self._at_rest()

    def _objects_changed(self) -> None:
        self._rebuild()

    # -- the arm in the world ----------------------------------------------------------------

    def _arm_at(self, t: float) -> _Pose:
        """Where the arm has the gripper at device instant ``t``."""
        assert self._gripper is not None
        joints, jaw, pose_fn = self._gripper
        q = np.array([a.commanded(t) for a in joints])
        pose = pose_fn(q, 0.0)
        rot = gripper_rotation(pose.yaw, pose.pitch, pose.roll)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, rot.ravel())
        return _Pose(np.asarray(pose.position) * MM, quat, rot, self._jaw_target(jaw.commanded(t)))

    def _jaw_target(self, opening_mm: float) -> float:
        """The jaw servos' target for an opening: each parallel jaw's half of it (m), or the
        pivoting jaw's angle (rad: its tip's arc over the pivot's radius)."""
        if self._pivot_mm is not None:
            return min(max(opening_mm / self._pivot_mm, 0.0), PIVOT_MAX_RAD)
        return min(max(opening_mm / 2, 0.0), 16.0) * MM

    def _opening_mm(self) -> float:
        """Where the jaws are (stopped on an object, or where they were sent), as the
        gripper's servo measures it: the gap, or the pivoting jaw's arc at its tip."""
        d = self._data
        assert d is not None
        if self._pivot_mm is not None:
            return float(d.qpos[self._jaw_q[0]]) * self._pivot_mm
        return float(d.qpos[self._jaw_q[0]] + d.qpos[self._jaw_q[1]]) / MM

    def _segment(self, seg: int) -> _Pose:
        """The arm at the start of 20 ms segment ``seg`` (cached until the next command)."""
        pose = self._segments.get(seg)
        if pose is None:
            if len(self._segments) > 4096:  # past segments are not needed again
                self._segments.clear()
            assert self._built is not None
            pose = self._arm_at(seg * POSE_EVERY * self._built.model.opt.timestep)
            self._segments[seg] = pose
        return pose

    def _commanded(self, axes: list[Axis]) -> None:
        self._segments.clear()
        self._steps = None

    def _teleported(self, axis: Axis) -> None:
        self._segments.clear()
        self._steps = None

    def _place_gripper(self, pose: _Pose, jaws: tuple[float, ...] | None = None) -> None:
        """Put the hand and the jaws where the arm has them (``pose``), at rest."""
        d = self._data
        if d is None or self._gripper is None:
            return
        p, quat, half = pose.p, pose.quat, pose.half
        d.mocap_pos[self._mocap], d.mocap_quat[self._mocap] = p, quat
        d.qpos[self._hand_q : self._hand_q + 3] = p
        d.qpos[self._hand_q + 3 : self._hand_q + 7] = quat
        d.qvel[self._hand_v : self._hand_v + 6] = 0.0
        for a, q in zip(self._jaw_q, jaws if jaws is not None else (half,) * 2, strict=False):
            d.qpos[a] = q
        d.ctrl[:] = half

    def attach_gripper(self, joints: list[Axis], jaw: Axis, pose: PoseFn) -> None:
        super().attach_gripper(joints, jaw, pose)
        if self._data is not None:
            self._place_gripper(self._arm_at(self.t))

    def _drive(self, k: int) -> None:
        """Mocap and jaw targets at step ``k``, between its segment's ends."""
        d = self._data
        assert d is not None
        seg, r = divmod(k, POSE_EVERY)
        steps = self._steps
        if steps is None or steps[0] != seg:
            a, b = self._segment(seg), self._segment(seg + 1)
            f = (np.arange(POSE_EVERY) / POSE_EVERY)[:, None]
            quat = a.quat + (b.quat - a.quat) * f
            quat /= np.linalg.norm(quat, axis=1, keepdims=True)
            half = (a.half + (b.half - a.half) * f[:, 0]).tolist()
            steps = self._steps = (seg, a.p + (b.p - a.p) * f, quat, half)
        d.mocap_pos[self._mocap] = steps[1][r]
        d.mocap_quat[self._mocap] = steps[2][r]
        d.ctrl[:] = steps[3][r]

    # -- time --------------------------------------------------------------------------------

    def advance(self, dt: float) -> None:
        """Whole 20 ms segments of the grid up to ``t + dt``, each stepped or, where nothing
        can happen in it, jumped: what happens depends on the grid, not on how the world
        was looked at. (At time scale 0 device time moves in whole segments; at real speed
        the world's objects may lag the arm by part of one.)"""
        m, d = self._ensure()
        target = self.t + dt
        h = m.opt.timestep
        while (self._k + POSE_EVERY) * h <= target + 1e-9:
            seg = self._k // POSE_EVERY
            last = math.floor((target + 1e-9) / h) // POSE_EVERY - 1  # the last whole one
            quiet = self._quiet(seg, last)
            if quiet:
                self._k += quiet * POSE_EVERY
                continue
            for _ in range(POSE_EVERY):
                self._k += 1
                if self._gripper is not None:
                    self._drive(self._k)
                mujoco.mj_step(m, d)
                if self._k % OBSERVE_EVERY == 0:
                    self._observe(self._k * h)
            self._asleep = self._at_rest()
            for i in list(self._released):
                if self._asleep:  # put down: where it now rests is its place
                    self._rest[i] = self.object_pose(i).base_mm
                    self._released.discard(i)
        self.t = target

    def horizon(self) -> float:
        # At time scale 0 the world runs to the end of the segment a move ends in.
        seg = POSE_EVERY * (self._built.model.opt.timestep if self._built else 0.002)
        end = super().horizon()
        rounded = math.ceil(end / seg) * seg
        return rounded if rounded >= end else rounded + seg  # never short of a move's end

    def now(self) -> float:
        with self.lock:
            t = super().now()
            if self.clock.time_scale == 0 and not self._asleep:
                self.stepping = True
                try:
                    self._come_to_rest()
                finally:
                    self.stepping = False
            return max(t, self.t)

    def settle(self) -> None:
        with self.lock:
            super().settle()
            self._come_to_rest()

    def _come_to_rest(self) -> None:
        """At time scale 0 a look finds the world at rest: it runs on until it is."""
        end = self.t + REST_MAX_S
        seg = POSE_EVERY * (self._built.model.opt.timestep if self._built else 0.002)
        while not self._asleep and self.t < end:
            self.advance(3 * seg)
        # Not at rest after REST_MAX_S (an object wedged against the still gripper, or
        # rocking on an edge, never quite stops): taken as it is. Otherwise every look would
        # run another REST_MAX_S of contacts, and the rig would stop answering for seconds.
        self._asleep = True

    def _at_rest(self) -> bool:
        d = self._data
        assert d is not None
        return all(np.max(np.abs(d.qvel[v : v + 6])) < REST_SPEED for v in self._obj_v)

    def _quiet(self, seg: int, last: int) -> int:
        """How many segments from ``seg`` (to ``last`` at most) nothing can happen in: all
        at rest and the gripper still or clear of every object. The gripper is put where
        the last of them ends."""
        assert self._built is not None and self._data is not None
        h = self._built.model.opt.timestep * POSE_EVERY
        n = last - seg + 1
        if self._gripper is None:
            return n if self._asleep else 0
        if not self.objects:
            self._place_gripper(self._segment(last + 1))
            return n
        if not self._asleep:
            return 0
        joints, jaw, _ = self._gripper
        if all(a.move.end() <= seg * h for a in [*joints, jaw]):
            if not self._touching:  # free jaws end where they were sent
                self._place_gripper(self._segment(last + 1))
            return n
        poses = [self._segment(s) for s in range(seg, last + 2)]
        p = np.array([x.p for x in poses]) / MM  # S + 1 segment ends, mm
        rot = np.array([x.rot for x in poses])
        # Between two samples the box moves as P does, plus its turn: only about the base's
        # axis (a joint-interpolated move keeps pitch and roll, sums of joint angles), which
        # moves its far corner (60 mm from P) by at most half P's way, P being 120 mm or more
        # from the axis (the arm's workspace); counted as 2 x in all.
        step = 2.0 * np.linalg.norm(np.diff(p, axis=0), axis=1)  # per segment
        lo, hi = REACH_MM if self._pivot_mm is None else PIVOT_REACH_MM
        lo = np.minimum(lo, [0.0, 0.0, -self.gripper_geometry.jaw_height_mm])  # deeper jaws
        clear = np.ones(n, bool)
        for b, obj in zip(self._built.object_bodies, self.objects, strict=True):
            e = np.einsum("sji,sj->si", rot, self._data.xpos[b] / MM - p)  # in the gripper frame
            gap = np.linalg.norm(np.maximum(np.maximum(lo - e, e - hi), 0.0), axis=1)
            free = gap - MARGIN_MM - math.hypot(obj.half_width, obj.height / 2)
            clear &= (free[:-1] > step) & (free[1:] > step)
        quiet = n if clear.all() else int(np.argmin(clear))
        if quiet:
            self._place_gripper(poses[quiet])
        return quiet

    # -- contacts and states -------------------------------------------------------------------

    def _observe(self, t: float) -> None:
        d = self._data
        assert d is not None
        if d.ncon == 0 and not self._touching:
            return
        now: set[tuple[int, int]] = set()
        squeezed: set[tuple[int, int]] = set()  # a jaw's face pressing on it, not its edge
        across = d.xmat[self._hand_body].reshape(3, 3)[:, 1]
        g1, g2 = d.contact.geom1[: d.ncon], d.contact.geom2[: d.ncon]
        for c, (a, b) in enumerate(zip(g1.tolist(), g2.tolist(), strict=True)):
            if a in self._gripper_geoms and b in self._obj_of_geom:
                pair = (a, self._obj_of_geom[b])
            elif b in self._gripper_geoms and a in self._obj_of_geom:
                pair = (b, self._obj_of_geom[a])
            else:
                continue
            if pair not in self._touching and pair not in now:
                self._touch[pair[1]] = self._contact(c, t)
            now.add(pair)
            if abs(float(d.contact.frame[c, :3] @ across)) > SQUEEZE_COS:
                squeezed.add(pair)
        self._touching = now
        # Held: squeezed between the jaws' faces (not carried on their top edges).
        left, right = self._jaw_geoms
        apart = self._opening_mm() * MM > HELD_MIN_OPENING_M
        held = {i for (g, i) in squeezed if g == left and (right, i) in squeezed}
        held = held if apart else set()
        for i in self._held - held:  # let go
            self._released.add(i)
            self._touch[i] = self._event("jaws_opened", i, t)
        self._held = held

    def _contact(self, c: int, t: float) -> Contact:
        m, d = self._ensure()
        con = d.contact[c]
        force = np.zeros(6)
        mujoco.mj_contactForce(m, d, c, force)
        a = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(con.geom1)) or "?"
        b = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(con.geom2)) or "?"
        p = con.pos / MM
        return Contact(t, a, b, (float(p[0]), float(p[1]), float(p[2])), float(force[0]))

    def _event(self, what: str, index: int, t: float) -> Contact:
        assert self._data is not None
        p = self._data.mocap_pos[self._mocap] / MM
        return Contact(t, what, f"object{index}", (float(p[0]), float(p[1]), float(p[2])), 0.0)

    def contacts(self) -> list[Contact]:
        with self.lock:
            self.now()
            _, d = self._ensure()
            return [self._contact(c, self.t) for c in range(d.ncon)]

    def object_pose(self, index: int) -> ObjectPose:
        with self.lock:
            _, d = self._ensure()
            assert self._built is not None
            b = self._built.object_bodies[index]
            rot = d.xmat[b].reshape(3, 3).copy()
            centre = d.xpos[b] / MM
            half = self.objects[index].height / 2
            return ObjectPose(centre - rot[:, 2] * half, rot)

    def object_status(self, index: int) -> ObjectStatus:
        with self.lock:
            self._ensure()
            touch = self._touch.get(index)
            if index in self._held:
                return ObjectStatus("held", touch)
            pose = self.object_pose(index)
            tilt = math.acos(float(np.clip(pose.rotation[2, 2], -1.0, 1.0)))
            if tilt > TOPPLED_RAD:
                return ObjectStatus("toppled", touch)
            if index in self._released:
                return ObjectStatus("fallen", touch)  # let go, not yet at rest
            rest = self._rest.get(index, pose.base_mm)
            moved = pose.base_mm - rest
            if moved[2] < -FALLEN_MM:
                return ObjectStatus("fallen", touch)
            if float(np.linalg.norm(moved)) > PUSHED_MM or tilt > PUSHED_RAD:
                return ObjectStatus("pushed", touch)
            return ObjectStatus("resting", touch)

    # -- the jaws ----------------------------------------------------------------------------

    def position(self, axis: Axis) -> float:
        with self.lock:
            if self._gripper is not None and axis is self._gripper[1]:
                self.now()
                self._ensure()
                return self._opening_mm()
            return super().position(axis)
