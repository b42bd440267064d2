"""One trial: a prepared rig, the daemon's own supervisor and control loops, and a scorer.

The scorer reads truth (it is the experimenter with a ruler); the controller does not.
Device time runs at 0, so a trial costs what the code costs.
"""

from __future__ import annotations

import asyncio
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from server.composition import rig_factory
from server.control.grasp import Outcome
from server.daemon.config import ControlConfig, DaemonConfig
from server.daemon.control import ControlService
from server.daemon.supervisor import Supervisor
from server.devices import names
from server.devices.arm.base import ArmBase
from server.devices.stand.base import StandBase
from server.experiments.scenario import ProtocolConfig, TrialSpec
from server.sim.oracle import OracleEstimator
from server.sim.rig import SimRig
from server.sim.task import DISTURBANCES
from server.sim.truth import Truth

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

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def make_rig(spec: TrialSpec, physics: str | None = None) -> SimRig:
    """The trial's rig; ``physics``: its world's backend (default: the rig's)."""
    return SimRig(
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
    )


def reference_point(truth: Truth, d_x_mm: float) -> np.ndarray:
    """D_x before the object's true centre of gravity, toward the base (docs/rig.md)."""
    assert truth.target is not None
    o = np.array(truth.target.centroid_mm)
    u = np.array([o[0], o[1], 0.0]) / math.hypot(o[0], o[1])
    return np.asarray(o - d_x_mm * u)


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
    cfg = DaemonConfig()
    cfg.rig.time_scale = 0.0
    # Frames when the loop looks, not at 25 per wall second: a trial, its frames' noise
    # included, is then a function of its seed (CameraConfig.on_demand).
    cfg.cameras.left.on_demand = cfg.cameras.right.on_demand = True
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
    )
    sup = Supervisor(cfg, build=rig_factory(rig))
    ctl = ControlService(sup)
    ctl.install()
    curve: list[list[float]] = []
    at_loop_end: dict[str, Truth] = {}

    def scorer(kind: str, data: dict[str, Any]) -> None:
        if kind == "grasp_repetition":
            truth = rig.truth()
            ref = reference_point(truth, protocol.d_x_mm)
            p = np.array(truth.gripper.position_mm)
            curve.append(np.abs(ref - p).tolist())
            at_loop_end["truth"] = truth
            # In the middle of the approach: never once the loop has stopped (the grasp that
            # follows is blind by design, as in the paper).
            mid = data["repetition"] == protocol.disturb_at_repetition and not data["reached"]
            if disturbance and mid:
                rig.disturb(disturbance)
        elif kind == "grasp_ballistic":
            at_loop_end["truth"] = rig.truth()

    ctl.subscribe(scorer)
    try:
        await sup.start()
        await _ready(sup)
        # The operator's set-up: the stand to where this trial wants it (after its
        # reference run), the heads pointed roughly at the object, the gripper in view.
        left, right, height = spec.stand_axes_mm
        stand, arm = sup.device(names.STAND, StandBase), sup.device(names.ARM, ArmBase)
        await stand.move_to(left_mm=left, right_mm=right, height_mm=height)
        rig.initialize()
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
    )
