"""Time to lift: from a grasp request to the object lifted, at real speed, phase by phase.

Each session is a freshly brought-up embedded rig (the default rig, device time scale 1)
and two grasps on it: a cold one (the first) and a warm one (the next, after the scene is
put back, with the search memory of the first). The moment of the lift is the simulator's
truth (the object held and risen), not the controller's word; the phases are the grasp's
own ``grasp_phase`` events, the grasping phase split at the instant the truth says the jaws
hold the object (ballistic: over, down, close; lift: up). ``vergence`` is the grasp's start:
the heads' settle, beside the arm's move to where the gripper was last seen (warm) or its
search sweep until a frame shows the gripper (cold). Beside it
stands the motions' physical limit: the time during which at least one device was moving,
the union of every commanded move's profile at the speeds the daemon runs the devices at
(the arm at its ``SP`` level, the heads at their set speed): what the grasp would take if
looking, computing and waiting cost nothing.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from server.bench.timing import summary

PHASES = ("acquiring", "vergence", "searching", "approaching", "ballistic", "lift")
"""The shares reported; ``vergence`` is the grasp's start (verging while the arm goes to
where the gripper was last seen, or sweeps for it), the rest are the grasp's phases of the
same name."""
TARGET_S = 5.0
LIFTED_MM = 40.0
"""The object counts as lifted when held and this far above where it rested (of the
ballistic plan's 50 mm lift)."""


def union_s(intervals: Sequence[tuple[float, float]], lo: float, hi: float) -> float:
    """Length of the union of ``intervals`` clipped to [lo, hi]."""
    spans = sorted((max(a, lo), min(b, hi)) for a, b in intervals if b > lo and a < hi)
    total, end = 0.0, -np.inf
    for a, b in spans:
        if b <= end:
            continue
        total += b - max(a, end)
        end = b
    return total


def _record_moves(rig: Any, into: list[tuple[float, float]]) -> None:
    """Note every move the backend is given, as a wall-clock interval (time scale 1)."""
    backend = rig.backend
    move = backend.move

    def recording(moves: Any) -> None:
        move(moves)
        now = time.monotonic()
        t = backend.t
        for m in moves:
            end = m.axis.move.end()
            if end > t:
                into.append((now, now + (end - t) * backend.clock.time_scale))

    backend.move = recording


async def _session(seed: int, timeout_s: float) -> list[dict[str, Any]]:
    """A fresh default rig and two grasps on it: the first cold (nothing seen yet), the
    second warm (after the object is put back where it was and the arm sent home: the
    search memory knows where the gripper was seen)."""
    from server.composition import rig_factory
    from server.daemon.config import DaemonConfig
    from server.daemon.control import ControlService
    from server.daemon.supervisor import Supervisor
    from server.devices import names
    from server.devices.arm.base import ArmBase

    cfg = DaemonConfig()
    cfg.rig.seed = seed
    cfg.rig.time_scale = 1.0
    sup = Supervisor(cfg, build=rig_factory())
    ctl = ControlService(sup)
    ctl.install()
    moves: list[tuple[float, float]] = []
    t0 = time.monotonic()
    out = []
    try:
        await sup.start()
        while not sup.snapshot()["ready"]:
            if time.monotonic() - t0 > timeout_s:
                raise TimeoutError(f"rig not ready: {sup.snapshot()['devices']}")
            await asyncio.sleep(0.02)
        _record_moves(sup.rig, moves)
        arm = sup.device(names.ARM, ArmBase)
        home = [float(v or 0.0) for v in (arm.pose()[k] for k in ("x_mm", "y_mm", "z_mm"))]
        base = sup.rig.truth().target.base_mm
        for k in range(2):
            if k:  # put the scene back as it was: an operator's next grasp
                await arm.open_jaw()
                await arm.move_to(*home)
                sup.rig.place_object(*base)
            await asyncio.sleep(0.5)  # the heads verge, as they do before an operator clicks
            r = await _timed(sup, ctl, cfg.control.grasp_method, moves, timeout_s)
            out.append({"seed": seed, "session_grasp": k + 1, **r})
    finally:
        await ctl.close()
        await sup.close()
    return out


async def _timed(
    sup: Any, ctl: Any, method: str, moves: list[tuple[float, float]], timeout_s: float
) -> dict[str, Any]:
    marks: list[tuple[str, float]] = []
    held_at: float | None = None
    lifted_at: float | None = None

    def on_event(kind: str, data: dict[str, Any]) -> None:
        if kind == "grasp_phase":
            marks.append((str(data["phase"]), time.monotonic()))

    async def watch_truth(rest_z: float) -> None:
        nonlocal held_at, lifted_at
        while lifted_at is None:
            obj = sup.rig.truth().target
            now = time.monotonic()
            if obj is not None and obj.held:
                held_at = held_at or now
                if obj.centroid_mm[2] - rest_z >= LIFTED_MM:
                    lifted_at = now
            await asyncio.sleep(0.01)

    unsubscribe = ctl.subscribe(on_event)
    watcher = asyncio.create_task(watch_truth(sup.rig.truth().target.centroid_mm[2]))
    try:
        start = time.monotonic()
        record = ctl.start_grasp(method)
        await asyncio.wait_for(ctl.wait(record.id), timeout_s)
        end = time.monotonic()
    finally:
        watcher.cancel()
        unsubscribe()
    stop = lifted_at if lifted_at is not None else end
    phases = dict.fromkeys(PHASES, 0.0)
    bounds = [("vergence", start), *marks, ("done", end)]
    for (name, a), (_, b) in itertools.pairwise(bounds):
        b = min(b, stop)
        if b <= a:
            continue
        if name == "grasping":
            split = held_at if held_at is not None and a <= held_at <= b else b
            phases["ballistic"] += split - a
            phases["lift"] += b - split
        elif name in phases:
            phases[name] += b - a
    return {
        "outcome": str(record.outcome),
        "reason": record.reason,
        "lifted": lifted_at is not None,
        "to_lift_s": stop - start,
        "grasp_s": end - start,
        "repetitions": len(record.repetitions),
        "phases_s": phases,
        "motion_s": union_s(moves, start, stop),
    }


def time_to_lift(n: int, seed: int = 0) -> dict[str, Any]:
    """``n`` sessions at real speed (seeds ``seed``...), each a fresh default rig with a cold
    and a warm grasp; the figures of each kind apart."""
    graspd = logging.getLogger("graspd")
    level = graspd.level
    graspd.setLevel(max(level, logging.WARNING))
    try:
        runs = [g for k in range(n) for g in asyncio.run(_session(seed + k, 120.0))]
    finally:
        graspd.setLevel(level)
    out: dict[str, Any] = {"sessions": n, "target_s": TARGET_S, "grasps": runs}
    for kind, k in (("cold", 1), ("warm", 2)):
        out[kind] = _figures([r for r in runs if r["session_grasp"] == k])
    return out


def _figures(runs: list[dict[str, Any]]) -> dict[str, Any]:
    lifted = [r for r in runs if r["lifted"]]
    out: dict[str, Any] = {"grasps": len(runs), "lifted": len(lifted)}
    if not lifted:
        return out
    to_lift = [r["to_lift_s"] for r in lifted]
    out["to_lift"] = summary(to_lift, "s")
    out["motion"] = summary([r["motion_s"] for r in lifted], "s")
    out["phase_median_s"] = {p: float(np.median([r["phases_s"][p] for r in lifted]))
                             for p in PHASES}  # fmt: skip
    total = sum(sum(r["phases_s"].values()) for r in lifted)
    out["phase_share"] = {
        p: sum(r["phases_s"][p] for r in lifted) / total if total else 0.0 for p in PHASES
    }
    out["met"] = float(np.median(to_lift)) <= TARGET_S
    return out


def lines(r: dict[str, Any]) -> list[str]:
    """The report's lines for ``time_to_lift``'s result."""
    out = [
        f"Time to lift at real speed: {r['sessions']} fresh default rigs, a cold grasp (the "
        "first) and a warm one (the next, search memory on) each; lifted by the truth"
    ]
    for kind in ("cold", "warm"):
        f = r[kind]
        if "to_lift" not in f:
            out.append(f"  {kind}: no grasp of {f['grasps']} lifted the object")
            continue
        t, m = f["to_lift"], f["motion"]
        out.append(
            f"  {kind}: {f['lifted']}/{f['grasps']} lifted; request to lift median "
            f"{t['median_s']:.2f} s (p90 {t['p90_s']:.2f}; target <= {r['target_s']:.0f} s "
            f"{'met' if f['met'] else 'not met'}); motions' limit median {m['median_s']:.2f} s"
        )
        out.append("    " + "  ".join(
            f"{p} {f['phase_median_s'][p]:.2f} s ({100 * f['phase_share'][p]:.0f} %)"
            for p in PHASES
        ))  # fmt: skip
    return out
