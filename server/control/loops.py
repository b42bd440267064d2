"""The asyncio loops that run the controllers on the daemon's devices.

Vergence is always on (a background task), and hands the head over to the grasp loop
while a grasp runs: the paper's sequence is look, estimate, move the arm, then let the
verging loop re-centre the object before the next look. The very same objects serve the
daemon and the experiment harness.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import logging
import math
import time
import uuid
from collections.abc import Callable, Coroutine, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from server.control.events import (
    GraspBallistic,
    GraspEvent,
    GraspOutcome,
    GraspPhase,
    GraspProbe,
    GraspRepetition,
)
from server.control.grasp import (
    GraspParams,
    Outcome,
    approach_step,
    ballistic_plan,
    cycling_at_best,
    excitation_step,
    for_arm,
    object_shift_px,
)
from server.control.place import Grip
from server.control.search import between, close_in_target, steer, sweep_path
from server.control.target import (
    TargetTrack,
    alike,
    compact,
    correspond,
    match,
    other,
    pick,
)
from server.control.vergence import (
    CameraVergence,
    Sighting,
    pose_ring,
    scan_done,
    scan_pattern,
    sightings,
    smallest,
)
from server.devices.arm.base import ArmBase
from server.devices.base import Device
from server.devices.camera.base import CameraBase
from server.devices.errors import DeviceError, LimitError, NotReady
from server.devices.ptu.base import PanTiltBase
from server.pipeline.affine import lsq_displacement
from server.pipeline.broyden import BroydenEstimator
from server.pipeline.estimator import (
    METHODS,
    DisplacementEstimator,
    Estimator,
    StereoObservation,
)
from server.pipeline.features import FeatureParams, ImageFeatures, ObjectFeatures, extract
from server.pipeline.learner import ModelLearner

log = logging.getLogger("graspd.control")
SIDES = ("left", "right")


TILT_DEG = (-10.0, -20.0)
"""Where a target is out of the arm's reach with the gripper as it is, the same P with the
gripper pitched down this far, in turn: the wrist then bends and reaches less far (an
SO-101 low near the table, whose unknown zeros put its nominal frame tens of millimetres
off). The estimate is told the pitch; the grasp's moves after keep it."""
TILT_REPORTED_DEG = 5.0
"""A pitch the arm reports at a grasp's start beyond this was left by an earlier grasp's
tilt; under it, the gripper is level (a Movemaster reports up to a degree off its 0)."""


def standing_tilt_deg(arm: ArmBase) -> float:
    """The pitch a gripper stands at before anyone here commands one: the arm's report if
    an earlier grasp left it tilted (beyond ``TILT_REPORTED_DEG``), else level."""
    reported = float(arm.pose().get("pitch_deg") or 0.0)
    return reported if abs(reported) >= TILT_REPORTED_DEG else 0.0


@dataclass
class RigHandles:
    """The devices the loops drive (the controller sees the rig through these only)."""

    arm: ArmBase
    ptus: dict[str, PanTiltBase]
    cameras: dict[str, CameraBase]
    target: TargetTrack | None = None
    """The operator's chosen object, followed in every look (None: the default rule's)."""
    others: Sequence[Device] = ()
    """The rig's serial devices (the stand too), whose health a lost view waits for."""


class GraspError(Exception):
    def __init__(self, outcome: Outcome, reason: str) -> None:
        super().__init__(reason)
        self.outcome = outcome
        self.reason = reason


async def look(
    rig: RigHandles, after: float, params: FeatureParams, timeout: float = 2.0
) -> dict[str, ImageFeatures]:
    """Features of the first frame of each camera exposed after ``after``."""
    frames = await asyncio.gather(
        *(rig.cameras[s].wait_frame(after=after, timeout=timeout) for s in SIDES)
    )
    loop = asyncio.get_running_loop()
    feats = await asyncio.gather(
        *(loop.run_in_executor(None, extract, f.image, params) for f in frames)
    )
    if rig.target is not None:
        feats = [rig.target.follow(s, f) for s, f in zip(SIDES, feats, strict=True)]
    return dict(zip(SIDES, feats, strict=True))


class VergenceLoop:
    def __init__(
        self, rig: RigHandles, params: FeatureParams | None = None, period_s: float = 0.1
    ) -> None:
        self.rig = rig
        self.params = params or FeatureParams()
        self.period_s = period_s
        self.enabled = True
        self.controllers = {s: CameraVergence() for s in SIDES}
        self._held = 0
        self._pending: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {}
        self.last_error_px: dict[str, float | None] = dict.fromkeys(SIDES)
        self.steps = 0
        self._lock = asyncio.Lock()

    def hold(self) -> None:
        self._held += 1

    def release(self) -> None:
        self._held = max(0, self._held - 1)
        track = self.rig.target
        if self._held == 0 and track is not None and track.auto:
            track.clear()  # the grasp's own choice ends with it

    def frame(self, aims: dict[str, tuple[float, float]]) -> None:
        """Hold the object at these offsets from each image's centre (px) from now on;
        the heads not named go back to the paper's fixation (the object at the centre)."""
        for side in SIDES:
            self.controllers[side].aim_px = aims.get(side, (0.0, 0.0))

    async def step_once(self, feats: dict[str, ImageFeatures] | None = None) -> bool:
        """One look-and-correct of both heads; returns True if a head moved."""
        # The background loop and a grasp both step: one at a time, or two moves would
        # interleave on the same unit and each learn from the other's motion.
        async with self._lock:
            return await self._step(feats)

    async def _step(self, feats: dict[str, ImageFeatures] | None) -> bool:
        if feats is None:
            feats = await look(self.rig, time.monotonic(), self.params)
        moves = {}
        for side in SIDES:
            obj = feats[side].obj
            ctl = self.controllers[side]
            if obj is None:
                self._pending.pop(side, None)
                self.last_error_px[side] = None
                continue
            uv = (float(obj.o[0]), float(obj.o[1]))
            if side in self._pending:
                moved, before = self._pending.pop(side)
                ctl.observe(moved, before, uv)
            self.last_error_px[side] = ctl.error_px(uv)
            dpan, dtilt = ctl.step(uv)
            if dpan or dtilt:
                moves[side] = ((dpan, dtilt), uv)
        if not moves:
            return False
        results = await asyncio.gather(
            *(self.rig.ptus[s].move_by(*m, wait=True) for s, (m, _) in moves.items()),
            return_exceptions=True,
        )
        # Only a move that was made may teach its loop the gain.
        for (side, move), result in zip(moves.items(), results, strict=True):
            if not isinstance(result, BaseException):
                self._pending[side] = move
                self._moved_target(side, move[0])
        for result in results:
            if isinstance(result, BaseException):
                raise result
        self.steps += 1
        return True

    def _moved_target(self, side: str, moved: tuple[float, float]) -> None:
        """A chosen object's image moves with the head by about the learnt gains."""
        if self.rig.target is not None:
            ctl = self.controllers[side]
            self.rig.target.head_moved(
                side, (ctl.pan.gain_px_per_rad * moved[0], ctl.tilt.gain_px_per_rad * moved[1])
            )

    async def look_toward(self, angles: dict[str, tuple[float, float]]) -> None:
        """Turn heads to these (pan, tilt) angles: a view the caller knows holds what is
        looked for (the demo's first grasp's). A move no loop made teaches no gain."""
        async with self._lock:
            before = {s: self.rig.ptus[s].angles() for s in angles}
            for s in angles:
                self._pending.pop(s, None)
            await asyncio.gather(*(self.rig.ptus[s].move_to(*a) for s, a in angles.items()))
            for s, (pan, tilt) in angles.items():
                self._moved_target(s, (pan - before[s][0], tilt - before[s][1]))

    async def choose(self, side: str, uv: tuple[float, float]) -> dict[str, list[float] | None]:
        """The operator's choice: the candidate at ``uv`` in ``side``'s image, and its match
        in the other image, followed from now on (raises NoCandidate)."""
        track = self.rig.target
        if track is None:
            raise RuntimeError("this rig keeps no chosen target")
        async with self._lock:
            raw = dataclasses.replace(self.rig, target=None)  # every candidate, unfollowed
            feats = await look(raw, time.monotonic(), self.params)
            chosen = pick(feats[side], uv)
            centres, gains = self._geometry()
            k = SIDES.index(side)
            found = match(chosen, feats[side], feats[other(side)],
                          (centres[k], centres[1 - k]), (gains[k], gains[1 - k]))  # fmt: skip
            track.choose({side: chosen.o, other(side): found.o})
            self._pending.clear()  # the next step centres another object: no gain to learn
        return track.as_dict()

    async def settle(self, max_steps: int = 6) -> dict[str, ImageFeatures]:
        """Verge until both heads are centred (or ``max_steps``); returns the last features."""
        feats = await look(self.rig, time.monotonic(), self.params)
        for _ in range(max_steps):
            if not await self.step_once(feats):
                break
            feats = await look(self.rig, time.monotonic(), self.params)
        return feats

    def _geometry(self) -> tuple[tuple[tuple[float, float], ...], tuple[tuple[float, float], ...]]:
        """(centres, gains) of the left and right heads, for the stereo checks."""
        c = [self.controllers[s] for s in SIDES]
        return (
            (c[0].centre, c[1].centre),
            tuple((x.pan.gain_px_per_rad, x.tilt.gain_px_per_rad) for x in c),
        )

    def agreed(self, feats: dict[str, ImageFeatures]) -> bool:
        """Whether the grasp may start on the object both images show without a scan: the
        operator's choice (matched when chosen), or one compact candidate in each image,
        alike in area (nothing else in view to take for it). Else the heads scan: several
        candidates, or two heads on unlike things, may be a distractor with the object out
        of view. (A scan costs some 6 s of head moves at real speed.)"""
        if any(feats[s].obj is None for s in SIDES):
            return False
        track = self.rig.target
        if track is not None and track.active:
            return not track.auto
        only = [feats[s].candidates for s in SIDES]
        return all(len(c) == 1 and compact(c[0]) for c in only) and alike(
            only[0][0].area, only[1][0].area
        )

    def keep(self, feats: dict[str, ImageFeatures]) -> None:
        """Follow the object both images show from now on (not the smallest blob of each
        later frame, which a gripper hiding the object makes a distractor), until the grasp
        ends; the operator's choice stays as it is."""
        track = self.rig.target
        if track is None or (track.active and not track.auto):
            return
        objs = {s: o for s in SIDES if (o := feats[s].obj) is not None}
        track.choose({s: o.o for s, o in objs.items()}, auto=True,
                     areas={s: o.area for s, o in objs.items()})  # fmt: skip

    async def acquire(
        self, feats: dict[str, ImageFeatures], rings: int = 5, overlap: float = 0.6
    ) -> tuple[dict[str, ImageFeatures], int]:
        """Find the object and verge both heads on it. The operator's chosen object: each
        head that does not see it scans (square rings around where it looks, a view's
        ``overlap`` apart, within the unit's limits) until it does. Else both heads scan
        past the first candidate (``scan_done``), take the smallest compact thing each saw,
        and must agree on it (``_mend``); the grasp then follows it (``keep``). Returns the
        features and how many head poses were looked at; raises GraspError (lost target) if
        a head's scan ends without the object, or only one head sees it apart."""
        async with self._lock:
            track = self.rig.target
            if track is not None and track.active and not track.auto:
                feats, poses = await self._scan_for(feats, rings, overlap)
            else:
                if track is not None:
                    track.clear()  # an earlier acquisition's choice: looked for afresh
                feats, poses = await self._scan_all(feats, rings, overlap)
        return await self.settle(), poses

    def _plans(
        self, sides: list[str], rings: int, overlap: float, clamp: bool = False
    ) -> dict[str, tuple[tuple[float, float], tuple[float, float], list[tuple[float, float]]]]:
        """Per head: where it starts, the scan's step, its poses."""
        plans = {}
        for side in sides:
            ptu = self.rig.ptus[side]
            fov = self.controllers[side].field_of_view_rad()
            step = (overlap * fov[0], overlap * fov[1])
            start = ptu.angles()
            plans[side] = (start, step, scan_pattern(start, step, ptu.limits_rad(), rings, clamp))
            self._pending.pop(side, None)  # a scan move teaches no gain
        return plans

    async def _scan_move(self, moves: dict[str, tuple[float, float]]) -> dict[str, ImageFeatures]:
        before = {s: self.rig.ptus[s].angles() for s in moves}
        await asyncio.gather(*(self.rig.ptus[s].move_to(*m) for s, m in moves.items()))
        for s, (pan, tilt) in moves.items():
            self._moved_target(s, (pan - before[s][0], tilt - before[s][1]))
        return await look(self.rig, time.monotonic(), self.params)

    async def _scan_for(
        self, feats: dict[str, ImageFeatures], rings: int, overlap: float
    ) -> tuple[dict[str, ImageFeatures], int]:
        """The operator's object: each head that does not see it scans until it does."""
        plans = {s: p[2] for s, p in self._plans(
            [s for s in SIDES if feats[s].obj is None], rings, overlap).items()}  # fmt: skip
        poses = 0
        while any(feats[s].obj is None for s in plans):
            moves = {s: plan.pop(0) for s, plan in plans.items()
                     if feats[s].obj is None and plan}  # fmt: skip
            if not moves:
                missing = [s for s in plans if feats[s].obj is None]
                raise GraspError(
                    Outcome.LOST_TARGET,
                    f"the object was not found: the {' and '.join(missing)} head scanned "
                    f"{poses} poses",
                )
            feats = await self._scan_move(moves)
            poses += 1
        return feats, poses

    def _sightings(self, side: str, feats: ImageFeatures, ring: int) -> list[Sighting]:
        cands = [((float(c.o[0]), float(c.o[1])), c.area) for c in feats.candidates
                 if compact(c)]  # fmt: skip
        return sightings(self.rig.ptus[side].angles(), cands, self.controllers[side], ring)

    async def _scan_all(
        self, feats: dict[str, ImageFeatures], rings: int, overlap: float
    ) -> tuple[dict[str, ImageFeatures], int]:
        """Both heads scan (``scan_done``), each verges on the smallest thing it saw, and
        the stereo check decides; the choice is then followed (``keep``)."""
        plans = self._plans(list(SIDES), rings, overlap, clamp=True)
        seen = {s: self._sightings(s, feats[s], 0) for s in SIDES}
        poses = 0
        while True:
            moves = {}
            for s, (start, step, plan) in plans.items():
                if plan and not scan_done(seen[s], pose_ring(plan[0], start, step)):
                    moves[s] = plan.pop(0)
            if not moves:
                break
            feats = await self._scan_move(moves)
            poses += 1
            for s, pose in moves.items():
                start, step, _ = plans[s]
                seen[s] += self._sightings(s, feats[s], pose_ring(pose, start, step))
        missing = [s for s in SIDES if not seen[s]]
        if missing:
            raise GraspError(
                Outcome.LOST_TARGET,
                f"the object was not found: the {' and '.join(missing)} head scanned {poses} poses",
            )
        aims = {s: smallest(seen[s]) for s in SIDES}
        raw = dataclasses.replace(self.rig, target=None)
        await asyncio.gather(*(self.rig.ptus[s].move_to(*a.direction)
                               for s, a in aims.items() if a is not None))  # fmt: skip
        feats = await look(raw, time.monotonic(), self.params)
        feats = {s: self._nearest_centre(s, feats[s], aims[s]) for s in SIDES}
        feats = self._mend(feats)
        self.keep(feats)
        return feats, poses

    def _nearest_centre(
        self, side: str, feats: ImageFeatures, aim: Sighting | None
    ) -> ImageFeatures:
        """The view aimed at a sighting: its object is the candidate nearest the centre of
        those of the sighting's size (any, if none is)."""
        c = self.controllers[side].centre

        def unlike(x: ObjectFeatures) -> bool:
            return aim is not None and not alike(x.area, aim.area)

        best = min(
            feats.candidates,
            key=lambda x: (unlike(x), float(np.hypot(x.o[0] - c[0], x.o[1] - c[1]))),
            default=None,
        )
        width = None if best is None else best.width_px
        return dataclasses.replace(feats, obj=best, object_width_px=width)

    def _mend(self, feats: dict[str, ImageFeatures]) -> dict[str, ImageFeatures]:
        """Heads aimed at the smallest thing each saw: alike in area, that is the object in
        both (the layout is no test here: with a wide baseline, objects at other depths
        shift by other amounts, and a distractors' chance alignment can outvote the object).
        Unlike, one head has not seen the object apart (merged with a neighbour, hidden, or
        beyond its scan): its match by the layout in that head's image, if one of its size
        is there, is taken; else the object is lost (not a distractor taken for it)."""
        objs = [feats[s].obj for s in SIDES]
        if objs[0] is None or objs[1] is None or alike(objs[0].area, objs[1].area):
            return feats
        centres, gains = self._geometry()
        k = 0 if objs[0].area < objs[1].area else 1
        side, o, ot = SIDES[k], feats[SIDES[k]], feats[SIDES[1 - k]]
        assert o.obj is not None
        if ot.candidates:
            found, gap = correspond(o.obj, o, ot, (centres[k], centres[1 - k]),
                                    (gains[k], gains[1 - k]))  # fmt: skip
            if gap <= 1.0 and alike(found.area, o.obj.area):
                log.info("event=acquire_mended %s=%s", other(side), found.o)
                return feats | {other(side): dataclasses.replace(
                    ot, obj=found, object_width_px=found.width_px)}  # fmt: skip
        raise GraspError(
            Outcome.LOST_TARGET,
            f"the object was not found: only the {side} head sees one that small "
            f"({o.obj.area:.0f} px² against {ot.obj.area if ot.obj else 0:.0f})",
        )

    async def run(self) -> None:
        while True:
            if self.enabled and self._held == 0:
                try:
                    await self.step_once()
                except (DeviceError, NotReady, LimitError) as e:
                    log.debug("vergence paused: %s", e)
                    await asyncio.sleep(0.5)
            await asyncio.sleep(self.period_s)


@dataclass
class GraspRecord:
    id: str = field(default_factory=lambda: uuid.uuid4().hex[:12])
    state: str = "running"
    """running, then done."""
    phase: str = "starting"
    """What the grasp is doing: starting, acquiring (the heads look for the object),
    searching (the arm brings the gripper into both views), approaching, grasping, done."""
    outcome: str | None = None
    reason: str | None = None
    repetitions: list[dict[str, Any]] = field(default_factory=list)
    started: float = field(default_factory=time.time)
    ended: float | None = None
    final_error_mm: list[float] | None = None
    """The estimated per-axis error to the reference point when the loop stopped."""

    def as_dict(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "state": self.state,
            "phase": self.phase,
            "outcome": self.outcome,
            "reason": self.reason,
            "repetitions": self.repetitions,
            "started": self.started,
            "ended": self.ended,
            "final_error_mm": self.final_error_mm,
        }

    def outcome_event(self) -> GraspOutcome:
        return GraspOutcome(
            self.id,
            time.time(),
            outcome=None if self.outcome is None else str(self.outcome),
            reason=self.reason,
            repetitions=len(self.repetitions),
            final_error_mm=self.final_error_mm,
            started=self.started,
            ended=self.ended,
        )


Listener = Callable[[str, dict[str, Any]], None]


ALL_METHODS = (*METHODS, "broyden")


@dataclass
class SearchMemory:
    """Where the gripper was last seen in both images, kept across a session's grasps: the
    next grasp's search starts there (the cameras still look at about the same place)."""

    last_seen_mm: np.ndarray | None = None
    """P (robot frame, mm) at the last look that found the gripper in both images."""

    def forget(self) -> None:
        self.last_seen_mm = None


CLOSE_IN_MIN_MM = 40.0
"""Nearer than this the approach's own steps close in."""
LEG_STEP_MM = 25.0
"""A leg looked at only at stops is looked at this often: the views' pencil is about 40 mm
deep along the lines at the scan height."""
STEER_ALIGNED_MM = 60.0
"""A one-image steer this short means the gripper stands before the object in that image."""
STEER_DESCENT_MM = 40.0
"""How far such a gripper descends per steer toward the other view's pencil."""
STEP_HALVINGS = 2
"""How often a look-and-move step that took the gripper out of a view, retaken with the
heads framing both, is halved from where both images showed it before the grasp ends
lost."""
OUT_OF_THE_WAY_MM = (150.0, 100.0, 60.0)
"""How far a gripper that may hide the object rises before the heads scan again (the first
of these within reach): from the search's height, out of the views."""


def _sighting_score(feats: dict[str, ImageFeatures]) -> int:
    """How good a frame pair is to steer from: a view with the gripper and the object
    counts two, one where the gripper hides the object one, both views with both one more."""
    views = [feats[s].gripper is not None for s in SIDES]
    apart = [v and feats[s].obj is not None for v, s in zip(views, SIDES, strict=True)]
    return sum(views) + sum(apart) + all(apart)


def _polar_heading(p: np.ndarray) -> float:
    return float(np.arctan2(p[1], p[0]))


def _blob_near(blobs: list[Any], point: np.ndarray, radius: float, lo: float, hi: float) -> bool:
    """A blob of area in [lo, hi] with its centroid within ``radius`` of ``point``."""
    return any(
        lo <= b.area <= hi and float(np.hypot(*(np.asarray(b.centroid) - point))) < radius
        for b in blobs
    )


def make_estimator(
    method: str, stripe_length_mm: float = 32.0, learner: ModelLearner | None = None
) -> Estimator:
    """The estimate by name: ours (paper, lsq, adaptive) or the Broyden baseline.
    ``learner``: adaptive's model corrections, kept by the caller across grasps."""
    if method == "broyden":
        return BroydenEstimator()
    return DisplacementEstimator(method, stripe_length_mm, learner=learner)


class GraspLoop:
    """One grasp: approach the reference point by eq 8, then the ballistic grasp."""

    def __init__(
        self,
        rig: RigHandles,
        vergence: VergenceLoop,
        params: GraspParams | None = None,
        method: str = "adaptive",
        features: FeatureParams | None = None,
        listener: Listener | None = None,
        estimator: Estimator | None = None,
        memory: SearchMemory | None = None,
        learner: ModelLearner | None = None,
    ) -> None:
        self.rig = rig
        self.memory = memory if memory is not None else SearchMemory()
        self.vergence = vergence
        arm = rig.arm
        self.params = for_arm(
            params or GraspParams(), arm.floor_mm, arm.fixed_jaw_mm, arm.jaw_range_mm[1]
        )
        self.estimator = estimator or make_estimator(method, self.params.stripe_length_mm, learner)
        self.features = features or FeatureParams()
        self.listener = listener
        self.fault_reason: str | None = None
        """Set before cancelling for a fault, so the outcome says faulted, not cancelled."""
        self.cancel_requested = False
        """Set when a cancel begins: a command dropped at its gate from then on is the
        cancel's doing, not a fault."""
        self.grip: Grip | None = None
        """Where the object sits in the jaws, once the lift's check saw it go up."""
        self._sighted: tuple[dict[str, ImageFeatures], np.ndarray] | None = None
        """A frame on the start's sweep that showed the gripper, and where the arm was."""
        self._swept = False
        """The search's sweep moved the arm: hand the gripper over near the object."""
        self._peeked = False
        """Whether the last watched move lasted long enough for frames on the way."""
        self._tilt_deg: float | None = None
        """The gripper's commanded pitch (``_pitch_deg``); None until first asked."""

    def _emit(self, event: GraspEvent) -> None:
        if self.listener is not None:
            self.listener(event.KIND, event.data())

    def _arm_xyz(self) -> np.ndarray:
        pose = self.rig.arm.pose()
        if pose["x_mm"] is None:
            raise GraspError(Outcome.FAULTED, "the arm has reported no pose")
        return np.array([pose["x_mm"], pose["y_mm"], pose["z_mm"]], float)

    def _observation(self, feats: dict[str, ImageFeatures]) -> StereoObservation:
        self._arm_xyz()  # raises if the arm has reported no pose
        yaw = self.rig.arm.gripper_yaw_rad()
        if yaw is None:
            raise GraspError(Outcome.FAULTED, "the arm has reported no gripper heading")
        jaw = self.rig.arm.jaw_mm
        return StereoObservation(
            feats["left"],
            feats["right"],
            self.rig.ptus["left"].angles(),
            self.rig.ptus["right"].angles(),
            yaw,
            self.params.jaw_open_mm if jaw is None else jaw,
            math.radians(self._pitch_deg()),
        )

    def _pitch_deg(self) -> float:
        """The gripper's pitch as this grasp commands it (0 level, negative down): what the
        moves ask for and the estimate is told. Not the arm's report, which on a Movemaster
        is the pitch its encoder counts make, up to a degree off the commanded 0."""
        if self._tilt_deg is None:  # until this grasp tilts it
            self._tilt_deg = standing_tilt_deg(self.rig.arm)
        return self._tilt_deg

    async def run(self, record: GraspRecord) -> GraspRecord:
        self.vergence.hold()
        try:
            await self._run(record)
            record.outcome = Outcome.SUCCEEDED
            record.reason = "object held after the lift"
        except GraspError as e:
            record.outcome, record.reason = e.outcome, e.reason
        except asyncio.CancelledError:
            record.outcome, record.reason = self._cancelled()
            raise
        except (DeviceError, NotReady) as e:
            if self.cancel_requested:
                record.outcome, record.reason = self._cancelled()
            else:
                record.outcome, record.reason = Outcome.FAULTED, str(e)
        finally:
            self.vergence.frame({})  # this grasp's framing, if any, is not the next one's
            self.vergence.release()
            record.state = record.phase = "done"
            record.ended = time.time()
            self._emit(record.outcome_event())
            err = record.final_error_mm
            log.info(
                "grasp=%s method=%s outcome=%s repetitions=%d took_s=%.1f final_error_mm=%s "
                "reason=%r",
                record.id, self.estimator.method, record.outcome, len(record.repetitions),
                record.ended - record.started,
                None if err is None else [round(e, 2) for e in err], record.reason,
            )  # fmt: skip
        return record

    def _phase(self, record: GraspRecord, phase: str) -> None:
        record.phase = phase
        self._emit(GraspPhase(record.id, time.time(), phase))

    def _cancelled(self) -> tuple[Outcome, str]:
        if self.fault_reason is not None:
            return Outcome.FAULTED, self.fault_reason
        return Outcome.CANCELLED, "cancelled"

    async def _move_by(self, cmd: np.ndarray) -> None:
        try:
            await self.rig.arm.move_by(*(float(c) for c in cmd))
        except LimitError as e:
            await self._tilted(self._arm_xyz() + cmd, e)

    async def _move_to(self, xyz: np.ndarray) -> None:
        """P to ``xyz``, the gripper's pitch kept (the estimate is told it at every look)."""
        try:
            x, y, z = (float(c) for c in xyz)
            await self.rig.arm.move_to(x, y, z, pitch_deg=self._pitch_deg())
        except LimitError as e:
            await self._tilted(xyz, e)

    def _reachable(self, xyz: np.ndarray, pitch_deg: float | None = None) -> bool:
        """Whether the arm would take P to ``xyz`` with the gripper at ``pitch_deg`` (None:
        its pitch as it is)."""
        x, y, z = (float(c) for c in xyz)
        pitch = self._pitch_deg() if pitch_deg is None else pitch_deg
        return self.rig.arm.reachable(x, y, z, pitch_deg=pitch)[0]

    async def _tilted(self, xyz: np.ndarray, refused: LimitError) -> None:
        """P to ``xyz``, which the arm refused with the gripper as it is, with the gripper
        tilted further down (``TILT_DEG``) where that is within reach; else unreachable."""
        now = self._pitch_deg()
        for pitch in TILT_DEG:
            if pitch < now - 0.5 and self._reachable(xyz, pitch):
                log.info("event=tilted pitch_deg=%.0f to=%s", pitch, np.round(xyz, 1))
                x, y, z = (float(c) for c in xyz)
                try:
                    await self.rig.arm.move_to(x, y, z, pitch_deg=pitch)
                except LimitError as e:
                    raise GraspError(Outcome.UNREACHABLE, str(e)) from e
                self._tilt_deg = pitch
                return
        raise GraspError(Outcome.UNREACHABLE, str(refused)) from refused

    def _seen(self, feats: dict[str, ImageFeatures]) -> bool:
        """Whether both images show the gripper and the object apart (the gripper may hide
        the object in one of them); if so, remember where the arm is."""
        if any(feats[s].gripper is None or feats[s].obj is None for s in SIDES):
            return False
        self.memory.last_seen_mm = self._arm_xyz()
        return True

    async def _start(self) -> dict[str, ImageFeatures]:
        """Verge on the object while the arm goes to where the gripper was last seen in both
        images (if it is not in view already), or else, with free-running cameras, the
        object in both images and the gripper in neither, while the arm sweeps its search
        lines until a frame shows the gripper: the motions are of different devices."""
        here = self._arm_xyz()
        first = self.memory.last_seen_mm
        if first is None and self._watching():
            seen = await look(self.rig, time.monotonic(), self.features)
            # Not with the object out of a view: the heads scan for it first, and an arm on
            # the way in front of them may hide it.
            if all(seen[s].gripper is None and seen[s].obj is not None for s in SIDES):
                await self._beside_settle(self._sweep_until_sighted(here))
                return await look(self.rig, time.monotonic(), self.features)
        if first is None or float(np.linalg.norm(first - here)) < 1.0:
            return await self.vergence.settle()
        await self._beside_settle(self._move_to(first))
        # The settle's last look may have been taken while the arm still moved.
        return await look(self.rig, time.monotonic(), self.features)

    async def _beside_settle(self, motion: Coroutine[Any, Any, Any]) -> None:
        """Run an arm motion beside the heads' settle; a failure of either stops both."""
        tasks = [asyncio.ensure_future(motion), asyncio.ensure_future(self.vergence.settle())]
        try:
            with contextlib.suppress(GraspError):  # out of reach: the search goes on from here
                await tasks[0]
            await tasks[1]
        except BaseException:
            for t in tasks:
                t.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            raise

    async def _sweep_until_sighted(self, here: np.ndarray) -> None:
        """The search's sweep, watched, until a frame shows the gripper in an image; what
        was seen is left for ``_search`` (``_sighted``)."""
        for xyz in sweep_path(self.rig.arm.search_poses(), here):
            if float(np.linalg.norm(xyz - here)) < 1.0:
                continue
            feats, sighting = await self._watched_move(here, xyz)
            if not self._peeked and sighting is None and not _sighting_score(feats):
                feats = await self._leg_back(here, xyz, feats)
            here = self._arm_xyz()
            self._swept = True
            if sighting is not None or any(feats[s].gripper is not None for s in SIDES):
                self._sighted = sighting or (feats, here)  # the best frame, and where
                return

    def _watching(self) -> bool:
        """Free-running cameras have frames while the arm moves; on-demand ones (the
        experiments' reproducible mode) render only when a look asks, so each move is
        looked at from its end, and a trial stays a function of its seed."""
        return not any(c.config.on_demand for c in self.rig.cameras.values())

    async def _search(self, feats: dict[str, ImageFeatures]) -> dict[str, ImageFeatures]:
        """Move the gripper until both cameras see it (the paper's section 6): steered by a
        view that shows it, else swept along the arm's search lines, watched on the way,
        and steered from the first sighting."""
        sighted, self._sighted = self._sighted, None
        if self._seen(feats) and not self._swept:  # in view from the start
            return feats
        if self.memory.last_seen_mm is not None and not self._seen(feats):
            self.memory.forget()  # seen there, and not now: the view changed
        if sighted is not None and all(feats[s].gripper is None for s in SIDES):
            feats = await self._steer(*sighted)  # seen on the start's sweep, not now
        else:
            feats = await self._steer(feats)
        if self._seen(feats):
            if not self._swept:
                return feats
            feats = await self._close_in(feats)  # found by the start's sweep
            if self._seen(feats):
                return feats
        here = self._arm_xyz()
        watch = self._watching()
        for xyz in sweep_path(self.rig.arm.search_poses(), here):
            if float(np.linalg.norm(xyz - here)) < 1.0:
                continue
            sighting = None
            if watch:
                feats, sighting = await self._watched_move(here, xyz)
            else:
                with contextlib.suppress(GraspError):  # out of reach: on from where it is
                    await self._move_to(xyz)
                feats = await look(self.rig, time.monotonic(), self.features)
            if not (watch and self._peeked) and sighting is None and not _sighting_score(feats):
                feats = await self._leg_back(here, xyz, feats)
            if not self._seen(feats):
                if sighting is not None:
                    feats = await self._steer(*sighting)
                elif any(feats[s].gripper is not None for s in SIDES):
                    feats = await self._steer(feats)
            if self._seen(feats):
                feats = await self._close_in(feats)
                if self._seen(feats):
                    return feats
            here = self._arm_xyz()
        raise GraspError(Outcome.LOST_TARGET, "the gripper was not found in both images")

    async def _out_of_the_way(self, feats: dict[str, ImageFeatures]) -> bool:
        """A gripper seen in either image goes straight up, out of the views, so that a
        second scan sees what it hid; False (nothing moved) if neither image shows it or no
        rise is within reach."""
        if all(feats[s].gripper is None for s in SIDES):
            return False
        here = self._arm_xyz()
        for rise in OUT_OF_THE_WAY_MM:
            target = here + np.array([0.0, 0.0, rise])
            if self._reachable(target):
                await self._move_to(target)
                return True
        return False

    async def _close_in(self, feats: dict[str, ImageFeatures]) -> dict[str, ImageFeatures]:
        """From where the search saw the gripper, above and often beyond the object (the
        views' pencil leans toward the cameras: there the gripper is on the cameras' rays
        to O), to just above the reference point by one estimate (``close_in_target``:
        straight, or sideways first and then down). Eq 8's steps from up there descend
        along those rays, where the gripper hides the object. Steered by a view that still
        shows it if not both do there, and back to where it was seen if that fails."""
        p = self.params
        obs = self._observation(feats)
        here = self._arm_xyz()
        disp, _ = lsq_displacement(
            obs.view("left"), obs.view("right"), p.stripe_length_mm,
            obs.jaw_mm + self.estimator.stripe_width_mm, obs.gripper_yaw, obs.gripper_pitch,
        )  # fmt: skip
        legs = close_in_target(here, disp, p.d_x_mm, p.z_min_mm)
        if float(np.linalg.norm(legs[-1] - here)) < CLOSE_IN_MIN_MM:
            return feats
        log.debug("event=search_close_in from=%s legs=%s", np.round(here), np.round(legs))
        try:
            for leg in legs:
                await self._move_to(leg)
        except GraspError:
            pass
        else:
            after = await self._steer(await look(self.rig, time.monotonic(), self.features))
            if self._seen(after):
                return after
        await self._move_to(here)
        feats = await look(self.rig, time.monotonic(), self.features)
        self._seen(feats)
        return feats

    async def _lost(self, reason: str) -> GraspError:
        """A view lost as a device fails is that device's doing: a camera frozen or black
        (its health check takes ``frozen_after`` frames and a poll to tell), a unit gone
        quiet (its reply timeout). Give them that time before blaming the target; a fault
        meanwhile ends the grasp as faulted, naming it. Cameras rendered on demand (the
        experiments' rig, no real time) have nothing to wait out."""
        cams = list(self.rig.cameras.values())
        if not any(c.config.on_demand for c in cams):
            since = time.monotonic()
            frozen = max(
                c.config.frozen_after / c.config.fps + c.config.poll_interval_s for c in cams
            )
            await asyncio.gather(
                asyncio.sleep(frozen), *(d.heard_from(since) for d in self.rig.others)
            )
        for d in [*cams, *self.rig.others]:
            if d.fault is not None:
                return GraspError(Outcome.FAULTED, f"{d.name}: {d.fault}")
        return GraspError(Outcome.LOST_TARGET, reason)

    async def _watched_move(
        self, start: np.ndarray, end: np.ndarray
    ) -> tuple[dict[str, ImageFeatures], tuple[dict[str, ImageFeatures], np.ndarray] | None]:
        """Move from ``start`` to ``end`` looking at every frame on the way. Returns the
        look after the move and, if a frame on the way showed the gripper in more images
        than that look, the best such frame's features with the pose the time says the arm
        was at then (a sighting to steer from)."""
        t0 = time.monotonic()
        move = asyncio.ensure_future(self._move_to(end))
        sighting: tuple[float, int, dict[str, ImageFeatures]] | None = None
        try:
            while not move.done():
                t = time.monotonic()
                peek = asyncio.ensure_future(look(self.rig, t, self.features))
                await asyncio.wait({peek, move}, return_when=asyncio.FIRST_COMPLETED)
                if not peek.done():  # the move ended first: its look is the one after it
                    peek.cancel()
                    break
                seen = peek.result()
                n = _sighting_score(seen)
                if n and (sighting is None or n > sighting[1]):
                    sighting = (t, n, seen)
            await move
        except GraspError:  # a pose out of reach: the search goes on from where the arm is
            return await look(self.rig, time.monotonic(), self.features), None
        except asyncio.CancelledError:
            move.cancel()  # a cancel has stopped the devices already
            raise
        except BaseException:
            # A look failed (a camera): the move's command ends before the error goes on,
            # so that no reply is left unread on the arm's line.
            with contextlib.suppress(Exception):
                await move
            raise
        t1 = time.monotonic()
        # Over in less than two frames' time (an instantaneous rig): nothing was seen on
        # the way, whatever the frames looked at.
        period = max(1.0 / c.config.fps for c in self.rig.cameras.values())
        self._peeked = t1 - t0 >= 2.0 * period
        feats = await look(self.rig, t1, self.features)
        n_end = _sighting_score(feats)
        log.debug("event=search_move to=%s took_s=%.2f sighting=%s seen=%s", np.round(end),
                  t1 - t0, sighting and (round(sighting[0] - t0, 2), sighting[1]),
                  self._both(feats))  # fmt: skip
        if sighting is None or n_end >= sighting[1]:
            return feats, None
        at = between(start, end, (sighting[0] - t0) / max(t1 - t0, 1e-3))
        return feats, (sighting[2], at)

    async def _leg_back(
        self, start: np.ndarray, end: np.ndarray, feats: dict[str, ImageFeatures]
    ) -> dict[str, ImageFeatures]:
        """A leg no frame watched on the way (on-demand cameras; an instantaneous rig): back
        along it from its end in steps a view's pencil deep, a look at each, until one shows
        the gripper; the look at the end's again if none does."""
        n = int(np.ceil(float(np.linalg.norm(end - start)) / LEG_STEP_MM))
        for k in range(n - 1, 0, -1):
            try:
                await self._move_to(between(start, end, k / n))
            except GraspError:
                break
            feats = await look(self.rig, time.monotonic(), self.features)
            if _sighting_score(feats):
                return feats
        return feats

    async def _steer(
        self, feats: dict[str, ImageFeatures], at: np.ndarray | None = None, tries: int = 4
    ) -> dict[str, ImageFeatures]:
        """Steer a gripper seen in one image toward the object by that image alone; one
        that hides the object where it is seen backs off along its axis. ``at``: where the
        arm was when ``feats`` were seen (a sighting on the way), if not where it is now.
        Seen in one image only, already before the object there, the gripper is above the
        other view's pencil: it descends along the one view's ray, a step each try."""
        p = self.params
        for _ in range(tries):
            here = self._arm_xyz()
            if at is None and self._seen(feats):
                return feats
            yaw = self.rig.arm.gripper_yaw_rad()
            if yaw is None:
                return feats
            origin = here if at is None else at
            # The gripper's heading then: as now, turned by the waist since.
            yaw += _polar_heading(origin) - _polar_heading(here)
            views = [(f.gripper, f.obj) for f in feats.values() if f.gripper is not None]
            g_w = (self.rig.arm.jaw_mm or p.jaw_open_mm) + self.estimator.stripe_width_mm
            moves = [steer(g, o.o, yaw, p.stripe_length_mm, g_w, p.d_x_mm)
                     for g, o in views if o is not None]  # fmt: skip
            if at is not None and self._both(feats):
                move = np.zeros(3)  # seen in both on the way: back to there
            elif moves:
                move = np.mean(moves, axis=0)
                if len(views) == 1 and float(np.hypot(*move[:2])) < STEER_ALIGNED_MM:
                    move[2] = -STEER_DESCENT_MM
            elif views:
                move = -p.d_x_mm * np.array([np.cos(yaw), np.sin(yaw), 0.0])
            else:
                return feats
            log.debug("event=search_steer move=%s views=%d", np.round(move), len(views))
            try:
                await self._move_to(origin + move)
            except GraspError:
                return feats
            at = None
            feats = await look(self.rig, time.monotonic(), self.features)
        self._seen(feats)
        return feats

    def _both(self, feats: dict[str, ImageFeatures]) -> bool:
        """Both images show the gripper and the object apart (no memory taken)."""
        return all(feats[s].gripper is not None and feats[s].obj is not None for s in SIDES)

    async def _run(self, record: GraspRecord) -> None:
        p = self.params
        self.estimator.reset()
        if not self.rig.arm.homed:
            raise GraspError(Outcome.FAULTED, "the arm is not homed")
        await self.rig.arm.set_jaw(p.jaw_open_mm)
        feats = await self._start()
        if any(feats[s].obj is None and feats[s].gripper is not None for s in SIDES):
            # The start's sweep put the gripper between a camera and the object: away
            # first, or the heads' scan below looks for it behind the gripper.
            sighted, self._sighted = self._sighted, None
            feats = await self._steer(*sighted) if sighted else await self._steer(feats)
        if not self.vergence.agreed(feats):
            self._phase(record, "acquiring")
            try:
                feats, poses = await self.vergence.acquire(feats)
            except GraspError as e:
                # The heads disagree, and the gripper is in a view: it may hide the object
                # there (the other head's blob is the object, this one's a distractor).
                if e.outcome != Outcome.LOST_TARGET or not await self._out_of_the_way(feats):
                    raise
                feats = await look(self.rig, time.monotonic(), self.features)
                feats, poses = await self.vergence.acquire(feats)
            log.info("grasp=%s event=acquired head_poses=%d", record.id, poses)
            if any(feats[s].obj is None for s in SIDES):
                raise GraspError(Outcome.LOST_TARGET, "the object is not seen in both images")
        self.vergence.keep(feats)
        self._phase(record, "searching")
        feats = await self._search(feats)
        self._phase(record, "approaching")
        step = None
        visits: list[tuple[np.ndarray, float]] = []
        for rep in range(1, p.max_repetitions + 1):
            obs = self._observation(feats)
            if not obs.complete():
                missing = [s for s in SIDES if feats[s].gripper is None or feats[s].obj is None]
                raise GraspError(
                    Outcome.LOST_TARGET, f"vision lost in the {' and '.join(missing)} image"
                )
            xyz = self._arm_xyz()
            t0 = time.monotonic()
            est = self.estimator.estimate(obs, xyz)
            if est.probe is not None:  # an exploratory move the method asked for
                record.repetitions.append(
                    {"repetition": rep, "time": time.time(), "arm_mm": xyz.tolist(),
                     "probe_mm": est.probe.tolist(), "reached": False}
                )  # fmt: skip
                self._emit(GraspProbe(record.id, **record.repetitions[-1]))
                await self._move_by(est.probe)
                feats = await look(self.rig, time.monotonic(), self.features)
                if not self._observation(feats).complete():
                    # The probe hid the object or took the gripper out of a view: the same
                    # move the other way teaches as much (the method sees where the arm is).
                    log.debug("grasp=%s event=probe_reversed probe_mm=%s", record.id, est.probe)
                    record.repetitions[-1]["probe_mm"] = (-est.probe).tolist()
                    await self._move_to(xyz - est.probe)
                    feats = await look(self.rig, time.monotonic(), self.features)
                continue
            step = approach_step(est.displacement, xyz, p)
            command, reached = step.command, step.reached
            if est.excite is not None:  # the method asks to see one direction alone
                command = excitation_step(command, est.excite, est.excite_room_mm)
                if command is not step.command and not self._reachable(xyz + command):
                    command = step.command  # the arm cannot go there: learn from the steps
                reached = reached and command is step.command
            error = float(np.max(np.abs(step.error)))
            excited = command is not step.command
            settled = (
                not reached and not excited and cycling_at_best(visits, xyz, error, p.revisit_mm)
            )
            if excited:  # a probe and its undoing are no cycle: the estimate is learning
                visits.clear()
            else:
                visits.append((xyz, error))
            record.final_error_mm = step.error.tolist()
            entry = {
                "repetition": rep,
                "time": time.time(),
                "arm_mm": xyz.tolist(),
                "estimate_mm": est.displacement.tolist(),
                "error_mm": step.error.tolist(),
                "command_mm": command.tolist(),
                "reached": reached,
                "compute_ms": (time.monotonic() - t0) * 1000,
            }
            record.repetitions.append(entry)
            self._emit(GraspRepetition(record.id, **entry))
            if settled:
                log.info("grasp=%s event=settled error_mm=%.2f (the arm cycles)", record.id, error)
            if reached or settled:
                self._phase(record, "grasping")
                await self._ballistic(xyz, est.displacement, feats)
                return
            feats = await self._step_in_view(record, xyz, command, feats)
        raise GraspError(
            Outcome.TIMED_OUT, f"reference point not reached in {p.max_repetitions} repetitions"
        )

    async def _step_in_view(
        self, record: GraspRecord, xyz: np.ndarray, command: np.ndarray,
        feats: dict[str, ImageFeatures],
    ) -> dict[str, ImageFeatures]:  # fmt: skip
        """One look-and-move step: move by ``command`` from ``xyz``, look, let the outer
        verging loop re-centre. The views are narrow (some 180 by 135 mm at the object):
        a step can carry the gripper out of one, and nothing can be estimated without it.
        Then the arm goes back to ``xyz``, where both images showed it, and takes the same
        step again with the heads framing both (``_frame_both``), then halved
        (``STEP_HALVINGS`` times at most); only a gripper lost from ``xyz`` too, or at the
        last try, ends the grasp."""
        p = self.params
        framed = False
        halving = 0
        while True:
            await self._move_by(command)
            before, feats = feats, await look(self.rig, time.monotonic(), self.features)
            # The heads stood still over the move: O moving in the images means the cameras
            # or the object moved under it, and the move's image motion is not the arm's.
            shift = object_shift_px(before, feats)
            if shift is not None and shift > p.object_still_px:
                log.debug("grasp=%s event=scene_moved shift_px=%.1f", record.id, shift)
                self.estimator.scene_moved()
            # The outer verging loop: re-centre if the object drifted (paper, section 6).
            if await self.vergence.step_once(feats):
                self.estimator.cameras_moved()
                feats = await look(self.rig, time.monotonic(), self.features)
            if all(feats[s].gripper is not None for s in SIDES):
                self._seen(feats)
                return feats
            if halving == STEP_HALVINGS:
                break
            log.debug(
                "grasp=%s event=step_left_view command_mm=%s framed=%s",
                record.id, np.round(command, 1), framed,
            )  # fmt: skip
            await self._move_to(xyz)
            feats = await look(self.rig, time.monotonic(), self.features)
            if any(feats[s].gripper is None for s in SIDES):
                break
            if not framed:  # first, both in view with room: the same step again
                framed, feats = True, await self._frame_both(feats)
                continue
            halving, command = halving + 1, command / 2
        raise await self._lost("the gripper left the view")

    async def _frame_both(self, feats: dict[str, ImageFeatures]) -> dict[str, ImageFeatures]:
        """Turn the heads so that each image holds the midpoint of O and the gripper's P at
        its centre, not O: at the reference point P is some 200 px from O and its stripes
        reach within a few pixels of the border (the views are some 180 by 135 mm at the
        object), so a step can carry a stripe out. Kept until the grasp ends; the estimate
        is told the cameras moved."""
        aims = {}
        for s in SIDES:
            g, o = feats[s].gripper, feats[s].obj
            if g is not None and o is not None:
                half = (o.o - g.p) / 2
                aims[s] = (float(half[0]), float(half[1]))
        self.vergence.frame(aims)
        log.debug("event=frame_both aims_px=%s", {s: np.round(a) for s, a in aims.items()})
        steps = self.vergence.steps
        feats = await self.vergence.settle(max_steps=4)
        if self.vergence.steps != steps:
            self.estimator.cameras_moved()
        return feats

    def _object_size_mm(self, feats: dict[str, ImageFeatures], jaw_mm: float) -> float | None:
        """The object's size across the jaws, by the jaws' own image scale (λ_β, section 6)."""
        sizes = []
        for s in SIDES:
            f = feats[s]
            if f.gripper is None or f.object_width_px is None:
                continue
            sizes.append(f.object_width_px * jaw_mm / f.gripper.g_w)
        return float(np.median(sizes)) if sizes else None

    async def _ballistic(
        self, xyz: np.ndarray, displacement: np.ndarray, feats: dict[str, ImageFeatures]
    ) -> None:
        p = self.params
        jaw = self.rig.arm.jaw_mm or p.jaw_open_mm
        size = self._object_size_mm(feats, jaw)
        plan = ballistic_plan(xyz, displacement, size, p)
        self._emit(GraspBallistic(None, time.time(), size, plan.opening_mm))
        obs = self._observation(feats)
        _, jac = lsq_displacement(
            obs.view("left"), obs.view("right"), p.stripe_length_mm,
            obs.jaw_mm + self.estimator.stripe_width_mm, obs.gripper_yaw, obs.gripper_pitch,
        )  # fmt: skip
        if plan.rise is not None:
            await self._move_to(plan.rise)
        await self._move_to(plan.above)
        await self.rig.arm.set_jaw(plan.open_mm)
        await self._move_to(plan.grasp)
        if plan.touch is not None:
            await self._move_to(plan.touch)
        await self.rig.arm.set_jaw(plan.opening_mm)
        await self.rig.arm.close_jaw()
        await self._move_to(plan.lift)
        after = await look(self.rig, time.monotonic(), self.features)
        # Held: a bright blob sits where the lift carried the object, in one image at least,
        # and in neither is it still where it stood. Held low between the jaws it may merge
        # with a stripe (a blob near the lifted gripper as large as a stripe and most of the
        # object together), or in one view with something bright behind it, which moves the
        # blob's centroid; left behind, only the stripes are near the lifted point, a
        # stripe's half-spacing away, and the object's own blob is where it was.
        lift_img = jac @ (plan.lift - plan.closes_at)
        p_img = jac @ (plan.lift - xyz)  # P's image motion from the last look to the lift
        held, behind, unseen = [], [], []
        for k, s in enumerate(SIDES):
            obj_before, g = feats[s].obj, feats[s].gripper
            if obj_before is None or g is None:
                continue
            radius = 0.3 * g.g_w
            g_after = after[s].gripper
            stripes = {b.label for b in g_after.stripes} if g_after is not None else set()
            # As find_object has it: no stripe, nothing oblong (jaws closed on nothing merge
            # their stripes into one oblong blob right where a lifted object would be).
            elongated = self.features.stripe_min_elongation
            others = [
                b for b in after[s].blobs if b.label not in stripes and b.elongation < elongated
            ]
            lifted = obj_before.o + lift_img[2 * k : 2 * k + 2]
            merged = max(b.area for b in g.stripes) + 0.4 * obj_before.area
            p_lifted = g.p + p_img[2 * k : 2 * k + 2]
            # Merged with a stripe it is still rounder than a stripe; both stripes of jaws
            # closed on nothing merge into one oblong blob there. Not so on a fixed jaw's
            # plate, whose stripes stay 36 mm apart: there an object held against the fixed
            # jaw, right under one of them, shows as that stripe grown by its area.
            plate = p.fixed_jaw_mm is not None
            round_ = [b for b in after[s].blobs if plate or b.elongation < elongated]
            if _blob_near(others, lifted, radius, obj_before.area * 0.4, np.inf) or _blob_near(
                round_, p_lifted, g.g_w, merged, np.inf
            ):
                held.append(s)
            elif _blob_near(
                others, obj_before.o, radius, obj_before.area * 0.4, obj_before.area * 2.5
            ):
                behind.append(s)
            else:
                unseen.append(s)
        if behind or (unseen and not held):
            sides = " and ".join(behind or unseen)
            raise GraspError(Outcome.FAILED, f"the object was not held after the lift ({sides})")
        self.grip = Grip(
            "", plan.closes_at, xyz + displacement,
            size if size is not None else 2 * p.jaw_open_mm,
        )  # fmt: skip
