"""One trial: a prepared rig, the daemon's own supervisor and control loops, and a scorer.

The scorer reads truth (it is the experimenter with a ruler); the controller does not.
Device time runs at 0, so a trial costs what the code costs.
"""

from __future__ import annotations

import asyncio
import math
import time
from dataclasses import asdict, dataclass, field, replace
from typing import Any, Literal

import numpy as np

from server.composition import rig_factory
from server.control.grasp import Outcome
from server.daemon.config import ControlConfig, DaemonConfig, RigConfig, default_devices
from server.daemon.control import ControlService
from server.daemon.supervisor import Supervisor
from server.devices import names
from server.devices.arm.base import ArmBase
from server.devices.stand.base import StandBase
from server.experiments.scenario import ProtocolConfig, TrialSpec
from server.sim.oracle import OracleEstimator
from server.sim.rig import SimRig
from server.sim.so101 import make_sim_rig
from server.sim.task import DISTURBANCES
from server.sim.truth import Truth

TRIAL_REPLY_TIMEOUT_S = 15.0
"""A device's reply timeout in a trial (wall seconds; the hardware's is 2 s)."""

__all__ = ["DISTURBANCES", "TrialResult", "make_rig", "reference_point", "run_trial"]


@dataclass
class TrialResult:
    index: int
    seed: int
    delta_range: tuple[float, float]
    delta_deg: float
    method: str
    disturbance: str | None
    outcome: str
    reason: str
    success: bool
    """The object was held after the lift (truth)."""
    error_mm: float | None
    """True distance from the gripper point to the reference point when the loop stopped."""
    error_xyz_mm: list[float] | None
    """The same, per axis: reference − P (x, y, z), mm."""
    repetitions: int
    wall_s: float
    curve: list[list[float]] = field(default_factory=list)
    """Per repetition, the true per-axis distance |reference − P| (x, y, z), mm."""
    gain: float | None = None
    """K of eq 8 the trial ran with (K_x = K_y = K_z), so that every table can say it."""
    gain_from: str | None = None
    """Where that K came from: a gains file's path, or "forced" (--gain)."""
    disturbed_at: int | None = None
    """The repetition a disturbance struck (None: none did, or none was asked for)."""

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def make_rig(spec: TrialSpec, physics: str | None = None) -> SimRig:
    """The trial's rig; ``physics``: its world's backend (default: the rig's)."""
    extra = {"joint_zero_deg": spec.rig.joint_zero_deg} if spec.rig.kind == "so101" else {}
    return make_sim_rig(
        spec.rig.kind,
        **extra,
        # The whole seed: mod 2³¹, a tuning trial (2⁶² above an evaluation one) would get
        # that evaluation trial's world.
        seed=spec.seed,
        time_scale=0.0,
        head=spec.head,
        stand_axes_mm=spec.stand_axes_mm,
        obj=spec.scene_object(),
        aim_error_deg=spec.aim_error_deg,
        ptu_zero_rad=spec.ptu_zero_rad,
        kin_error_scale=spec.kin_error_scale,
        physics=physics,
        gripper=spec.gripper,
        imaging=spec.imaging,
        repeatability_mm=spec.repeatability_mm,
        backlash_deg=spec.backlash_deg,
        distractors=[d.scene_object() for d in spec.distractors],
    )


def reference_point(truth: Truth, d_x_mm: float) -> np.ndarray:
    """D_x before the object's true centre of gravity, toward the base (docs/rig.md)."""
    assert truth.target is not None
    o = np.array(truth.target.centroid_mm)
    u = np.array([o[0], o[1], 0.0]) / math.hypot(o[0], o[1])
    return np.asarray(o - d_x_mm * u)


def daemon_config(
    kind: Literal["paper", "so101"], protocol: ProtocolConfig, gain: float
) -> DaemonConfig:
    """The daemon's config for an experiment on rig ``kind``: device time 0, frames when the
    loop looks, the gain K, the protocol's tolerance and repetitions."""
    cfg = DaemonConfig(rig=RigConfig(kind=kind), devices=default_devices(kind))
    cfg.rig.time_scale = 0.0
    # Frames when the loop looks, not at 25 per wall second: a trial, its frames' noise
    # included, is then a function of its seed (CameraConfig.on_demand).
    cfg.cameras.left.on_demand = cfg.cameras.right.on_demand = True
    # Device time stands still, so a reply is late only by the wall time the simulator's
    # work takes, which a loaded machine stretches past the hardware's 2 s: a hang detector
    # only, loose enough that the load cannot decide a trial.
    for name, dev in cfg.devices.items():
        if hasattr(dev, "timeout_s"):
            cfg.devices[name] = replace(dev, timeout_s=max(dev.timeout_s, TRIAL_REPLY_TIMEOUT_S))
    for cam in (cfg.cameras.left, cfg.cameras.right):
        cam.frame_timeout_s = max(cam.frame_timeout_s, TRIAL_REPLY_TIMEOUT_S)
    cfg.control = ControlConfig(
        # Off while the operator sets the rig up (the stand moves, the heads are re-aimed by
        # hand): a loop verging then learns from motion it did not make. The grasp verges.
        vergence_at_start=False,
        k_x=gain,
        k_y=gain,
        k_z=gain,
        d_x_mm=protocol.d_x_mm,
        tolerance_mm=protocol.tolerance_mm,
        max_repetitions=protocol.max_repetitions,
        watchdog_stall_s=3 * TRIAL_REPLY_TIMEOUT_S,
    )
    return cfg


async def _ready(sup: Supervisor, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not sup.snapshot()["ready"]:
        if time.monotonic() > deadline:
            raise TimeoutError(f"rig not ready: {sup.snapshot()['devices']}")
        await asyncio.sleep(0.02)


async def run_trial(
    spec: TrialSpec,
    method: str,
    protocol: ProtocolConfig,
    disturbance: str | None = None,
    physics: str | None = None,
    *,
    gain: float,
    gain_from: str = "forced",
) -> TrialResult:
    """One trial at the proportional gain K = ``gain`` on every axis (eq 8); a set-up that
    breaks is an ``error`` result, not the end of the run."""
    t0 = time.monotonic()
    try:
        result = await _run_trial(spec, method, protocol, gain, disturbance, t0, physics)
    except Exception as e:
        result = TrialResult(
            index=spec.index,
            seed=spec.seed,
            delta_range=spec.delta_range,
            delta_deg=spec.delta_deg,
            method=method,
            disturbance=disturbance,
            outcome="error",
            reason=f"{type(e).__name__}: {e}",
            success=False,
            error_mm=None,
            error_xyz_mm=None,
            repetitions=0,
            wall_s=time.monotonic() - t0,
        )
    result.gain, result.gain_from = gain, gain_from
    return result


async def _run_trial(
    spec: TrialSpec,
    method: str,
    protocol: ProtocolConfig,
    gain: float,
    disturbance: str | None,
    t0: float,
    physics: str | None = None,
) -> TrialResult:
    rig = make_rig(spec, physics)
    cfg = daemon_config(spec.rig.kind, protocol, gain)
    sup = Supervisor(cfg, build=rig_factory(rig))
    ctl = ControlService(sup)
    ctl.install()
    curve: list[list[float]] = []
    at_loop_end: dict[str, Truth] = {}
    strike = spec.disturb_at or protocol.disturb_at_repetition
    struck: list[int] = []

    def scorer(kind: str, data: dict[str, Any]) -> None:
        if kind == "grasp_repetition":
            truth = rig.truth()
            ref = reference_point(truth, protocol.d_x_mm)
            p = np.array(truth.gripper.position_mm)
            curve.append(np.abs(ref - p).tolist())
            at_loop_end["truth"] = truth
            # In the middle of the approach: never once the loop has stopped (the grasp that
            # follows is blind by design, as in the paper).
            mid = data["repetition"] == strike and not data["reached"]
            if disturbance and mid:
                rig.disturb(disturbance)
                struck.append(strike)
        elif kind == "grasp_ballistic":
            at_loop_end["truth"] = rig.truth()

    ctl.subscribe(scorer)
    try:
        await sup.start()
        await _ready(sup)
        # The operator's set-up: the stand to where this trial wants it (after its
        # reference run), the heads pointed roughly at the object, the gripper in view.
        left, right, height = spec.stand_axes_mm
        arm = sup.device(names.ARM, ArmBase)
        if names.STAND in sup.devices:  # the SO-101's heads are on a frame set up so
            stand = sup.device(names.STAND, StandBase)
            await stand.move_to(left_mm=left, right_mm=right, height_mm=height)
        rig.initialize()
        # initialize turns the heads behind the drivers' backs (by hand, as an operator
        # would): the drivers know it only from their next poll. Without waiting for it
        # the first relative move resolves from the pose read at connect, up to 27° away,
        # and the trial starts from there, not where its seed put the heads.
        since = time.monotonic()
        heads = [sup.devices[names.ptu(s)] for s in names.SIDES if names.ptu(s) in sup.devices]
        await asyncio.gather(*(d.heard_from(since) for d in heads))
        await arm.move_to(*spec.gripper_start_mm)
        estimator = OracleEstimator(rig) if method == "oracle" else None
        record = ctl.start_grasp(None if estimator else method, estimator=estimator)
        await ctl.wait(record.id)
    finally:
        await ctl.close()
        await sup.close()
    truth_end = at_loop_end.get("truth")
    error = error_xyz = None
    if truth_end is not None:
        ref = reference_point(truth_end, protocol.d_x_mm)
        diff = ref - np.array(truth_end.gripper.position_mm)
        error, error_xyz = float(np.linalg.norm(diff)), diff.tolist()
    final = rig.truth().target
    held = final is not None and final.held and final.base_mm[2] > spec.object_base_mm[2] + 10.0
    return TrialResult(
        index=spec.index,
        seed=spec.seed,
        delta_range=spec.delta_range,
        delta_deg=spec.delta_deg,
        method=method,
        disturbance=disturbance,
        outcome=str(record.outcome),
        reason=record.reason or "",
        success=held and record.outcome == Outcome.SUCCEEDED,
        error_mm=error,
        error_xyz_mm=error_xyz,
        repetitions=len(record.repetitions),
        wall_s=time.monotonic() - t0,
        curve=curve,
        disturbed_at=struck[0] if struck else None,
    )
