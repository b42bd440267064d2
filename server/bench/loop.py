"""The estimate and control step, grasps end to end, and experiments against workers."""

from __future__ import annotations

import asyncio
import gc
import itertools
import logging
import math
import time
from typing import Any

import numpy as np

from server.bench.frames import Scene
from server.bench.timing import summary, time_calls
from server.control.grasp import GraspParams, approach_step
from server.pipeline.estimator import METHODS, DisplacementEstimator, StereoObservation
from server.pipeline.features import FeatureParams, extract

BENCH_GAIN = 0.9
"""K of eq 8 for the bench's timed trials: it times trials, so any one gain does (0.9 is the
README's Table 1 at one gain)."""
PAPER_HZ = (2.5, 3.0)
"""The paper's loop rate."""


# -- the estimate and the control step ------------------------------------------------------------


def observation(scene: Scene) -> tuple[StereoObservation, np.ndarray]:
    """What the controller knows of a scene: features of a fresh pair, the units' positions
    times their resolution, the arm's reported pose and heading, the commanded opening."""
    rig = scene.rig
    left, right = scene.pair()
    fp = FeatureParams()
    fl, fr = extract(left, fp), extract(right, fp)

    def angles(ptu: Any) -> tuple[float, float]:
        res = ptu.resolution_rad
        return round(ptu.pan.position()) * res, round(ptu.tilt.position()) * res

    xyz = np.round(rig.arm.reported_pose()[:3], 1)
    obs = StereoObservation(
        fl,
        fr,
        angles(rig.ptu_left),
        angles(rig.ptu_right),
        math.atan2(xyz[1], xyz[0]),
        32.0,
    )
    if not obs.complete():
        raise RuntimeError("bench scene: the gripper or the object is not seen in both images")
    return obs, xyz


def estimate_step(scene: Scene, calls: int) -> dict[str, Any]:
    """Microseconds per call of each estimate and of ``approach_step``.

    Two looks of one scene, the arm moved 6 mm between them, alternate: the adaptive
    estimator updates its correction on every call, as in the loop.
    """
    here = scene.gripper_mm.copy()
    a = observation(scene)
    scene.move_arm(here + np.array([6.0, -4.0, 3.0]))
    b = observation(scene)
    scene.move_arm(here)
    looks = [a, b]
    out: dict[str, Any] = {"calls": calls}
    params = GraspParams()
    delta = np.zeros(3)
    for method in METHODS:
        est = DisplacementEstimator(method)
        k = [0]

        def call(est: DisplacementEstimator = est, k: list[int] = k) -> None:
            obs, xyz = looks[k[0] % 2]
            k[0] += 1
            est.estimate(obs, xyz)

        call()  # warm-up (and the adaptive estimator's first look)
        gc.collect()
        out[method] = summary(time_calls(call, calls), "us")
        delta = est.estimate(*a).displacement
    xyz = a[1]
    gc.collect()
    out["approach_step"] = summary(
        time_calls(lambda: approach_step(delta, xyz, params), calls), "us"
    )
    return out


# -- grasps end to end on the embedded rig --------------------------------------------------------


async def _grasp(seed: int, time_scale: float, timeout_s: float) -> dict[str, Any]:
    from server.composition import rig_factory
    from server.daemon.config import DaemonConfig
    from server.daemon.control import ControlService
    from server.daemon.supervisor import Supervisor

    cfg = DaemonConfig()
    cfg.rig.seed = seed
    cfg.rig.time_scale = time_scale
    sup = Supervisor(cfg, build=rig_factory())
    ctl = ControlService(sup)
    ctl.install()
    t0 = time.monotonic()
    try:
        await sup.start()
        while not sup.snapshot()["ready"]:
            if time.monotonic() - t0 > timeout_s:
                raise TimeoutError(f"rig not ready: {sup.snapshot()['devices']}")
            await asyncio.sleep(0.02)
        ready_s = time.monotonic() - t0
        record = ctl.start_grasp(cfg.control.grasp_method)
        await asyncio.wait_for(ctl.wait(record.id), timeout_s)
    finally:
        await ctl.close()
        await sup.close()
    stamps = [float(r["time"]) for r in record.repetitions]
    ended = record.ended if record.ended is not None else time.time()
    return {
        "seed": seed,
        "method": cfg.control.grasp_method,
        "outcome": str(record.outcome),
        "repetitions": len(stamps),
        "bring_up_s": ready_s,
        "grasp_s": ended - record.started,
        "to_first_repetition_s": (stamps[0] - record.started) if stamps else None,
        "repetition_intervals_s": [b - a for a, b in itertools.pairwise(stamps)],
        "after_last_repetition_s": (ended - stamps[-1]) if stamps else None,
        "compute_ms": [float(r["compute_ms"]) for r in record.repetitions if "compute_ms" in r],
    }


def _camera_fps() -> float:
    from server.daemon.config import DaemonConfig

    return float(DaemonConfig().cameras.left.fps)


def grasps(n: int, time_scale: float, seed: int = 0) -> dict[str, Any]:
    """``n`` grasps, each on a freshly brought-up embedded rig (seeds ``seed``...).

    Per grasp: from the grasp's start to its end (vergence, search, the approach loop, the
    ballistic grasp and the check). Per repetition: between consecutive repetitions'
    timestamps (``GraspRecord.repetitions``): move, look, verge and estimate, the loop's
    period.
    """
    graspd = logging.getLogger("graspd")
    level = graspd.level
    graspd.setLevel(max(level, logging.WARNING))
    timeout = 60.0 if time_scale == 0 else 60.0 + 120.0 * time_scale
    try:
        runs = [asyncio.run(_grasp(seed + k, time_scale, timeout)) for k in range(n)]
    finally:
        graspd.setLevel(level)
    intervals = [x for r in runs for x in r["repetition_intervals_s"]]
    compute = [x for r in runs for x in r["compute_ms"]]
    out: dict[str, Any] = {
        "time_scale": time_scale,
        "grasps": runs,
        "succeeded": sum(r["outcome"] == "succeeded" for r in runs),
        "per_grasp": summary([r["grasp_s"] for r in runs], "s"),
        "repetitions_mean": float(np.mean([r["repetitions"] for r in runs])),
        "bring_up": summary([r["bring_up_s"] for r in runs], "s"),
        "camera_fps": _camera_fps(),
    }
    if intervals:
        per = summary(intervals, "s")
        out["per_repetition"] = per
        out["loop_hz"] = 1.0 / per["median_s"]
        out["paper_hz"] = list(PAPER_HZ)
    if compute:
        out["estimate_and_step_ms"] = summary([c / 1e3 for c in compute], "ms")
    return out


# -- experiments against trials and workers -------------------------------------------------------


def experiments(
    trial_counts: tuple[int, ...], workers: tuple[int, ...], method: str = "adaptive", seed: int = 1
) -> list[dict[str, Any]]:
    """Wall time of ``run_jobs`` for each number of trials and workers (device time 0)."""
    from server.experiments.runner import Job, run_jobs
    from server.experiments.scenario import Scenario, trials

    scenario = Scenario()
    rows = []
    graspd = logging.getLogger("graspd")
    level = graspd.level
    try:
        for n in trial_counts:
            specs = trials(scenario, -(-n // 3), seed)[:n]
            jobs = [Job(s, method, None, scenario.protocol, BENCH_GAIN) for s in specs]
            one: float | None = None
            for w in workers:
                gc.collect()
                t0 = time.monotonic()
                results = run_jobs(jobs, w)
                wall = time.monotonic() - t0
                one = wall if w == 1 else one
                rows.append(
                    {
                        "trials": n,
                        "workers": w,
                        "method": method,
                        "wall_s": wall,
                        "per_trial_s": wall / n,
                        "trials_per_s": n / wall,
                        "speedup_vs_1_worker": (one / wall) if one else None,
                        "trial_wall_s_mean": float(np.mean([r.wall_s for r in results])),
                        "succeeded": sum(r.success for r in results),
                    }
                )
    finally:
        graspd.setLevel(level)
    return rows


# -- the world's physics ---------------------------------------------------------------------------


def world_physics(n: int, method: str = "lsq", seed: int = 1) -> list[dict[str, Any]]:
    """Trial wall time at device time 0 on each world backend, the same trials, each trial
    run on one backend and then the other (so that both see the same machine load)."""
    from server.experiments.scenario import Scenario, trials
    from server.experiments.trial import run_trial
    from server.sim.rig import PHYSICS

    scenario = Scenario()
    specs = trials(scenario, -(-n // 3), seed)[:n]
    walls: dict[str, list[float]] = {p: [] for p in PHYSICS}
    ok = dict.fromkeys(PHYSICS, 0)
    graspd = logging.getLogger("graspd")
    level = graspd.level
    graspd.setLevel(logging.CRITICAL)  # a kinematic world holds nothing: failures expected
    try:
        for spec in specs:
            for physics in PHYSICS:
                r = asyncio.run(
                    run_trial(spec, method, scenario.protocol, physics=physics, gain=BENCH_GAIN)
                )
                walls[physics].append(r.wall_s)
                ok[physics] += r.success
    finally:
        graspd.setLevel(level)
    base = float(np.mean(walls["kinematic"]))
    return [
        {
            "physics": p,
            "trials": len(specs),
            "method": method,
            "trial_wall_s_mean": float(np.mean(walls[p])),
            "trial_wall_s_median": float(np.median(walls[p])),
            "vs_kinematic": float(np.mean(walls[p])) / base if base > 0 else None,
            "succeeded": ok[p],
        }
        for p in PHYSICS
    ]
