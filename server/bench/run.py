"""One bench run: every section in turn, one dict with every figure."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from typing import Any

from server.bench import frames, loop, speed, timing, vision


@dataclass(frozen=True)
class BenchOptions:
    quick: bool = False
    scenes: int = 12
    """Stereo pairs of the segmentation comparison (one scene each)."""
    rounds: int = 60
    """Passes over the pairs per method."""
    size_scenes: int = 4
    size_rounds: int = 40
    profile_calls: int = 200
    estimate_calls: int = 3000
    grasps_fast: int = 5
    """Grasps at device time 0 (the code's own cost)."""
    grasps_real: int = 2
    """Grasps at real device speed (time_scale 1); 0 skips them."""
    lift_sessions: int = 5
    """Sessions (a cold and a warm grasp each) timed to the lift at real speed; 0 skips."""
    trials: tuple[int, ...] = (6, 12)
    workers: tuple[int, ...] = (1, 2)
    seed: int = 1

    @classmethod
    def make(cls, quick: bool = False, repeat: int | None = None, **kw: Any) -> BenchOptions:
        """The full run, or ``quick``: few pairs and rounds, one fast grasp, no real-speed
        grasps, small experiments. ``repeat`` overrides every repetition count."""
        base: dict[str, Any] = {}
        if quick:
            base = {
                "quick": True,
                "scenes": 3,
                "rounds": 5,
                "size_scenes": 1,
                "size_rounds": 3,
                "profile_calls": 20,
                "estimate_calls": 200,
                "grasps_fast": 1,
                "grasps_real": 0,
                "lift_sessions": 0,
                "trials": (1, 2),
            }
        if repeat is not None:
            r = max(1, repeat)
            base.update(rounds=r, size_rounds=r, profile_calls=r, estimate_calls=max(r, 10))
        base.update({k: v for k, v in kw.items() if v is not None})
        return cls(**base)


Progress = Callable[[str], None]


def run(opts: BenchOptions, progress: Progress | None = None) -> dict[str, Any]:
    loads: list[dict[str, Any]] = []
    meter: list[tuple[str, timing.CpuMeter]] = []

    def close_section() -> None:
        if meter:
            name, m = meter.pop()
            loads.append({"section": name, **m.stop()})

    def say(text: str) -> None:
        close_section()
        meter.append((text, timing.CpuMeter()))
        if progress is not None:
            progress(text)

    t_start = time.monotonic()
    out: dict[str, Any] = {
        "bench": {
            "started": datetime.now(UTC).isoformat(timespec="seconds"),
            "options": asdict(opts),
        },
        "machine": timing.machine(),
    }

    say(f"rendering {opts.scenes} stereo pairs")
    scenes = frames.scenes(opts.scenes, opts.seed)
    pairs = [s.pair() for s in scenes]
    out["frames"] = {
        "pairs": len(pairs),
        "width": frames.SIZE[0],
        "height": frames.SIZE[1],
        "digest": frames.digest(pairs),
        "scenes": [
            {
                "seed": s.spec.seed,
                "delta_deg": s.spec.delta_deg,
                "gripper_mm": s.gripper_mm.tolist(),
                "object_base_mm": list(s.spec.object_base_mm),
                "distractor": True,
            }
            for s in scenes
        ],
    }

    say(f"segmentation: 4 methods x {len(pairs)} pairs x {opts.rounds} rounds")
    seg = vision.compare(pairs, opts.rounds)
    seg["frames_digest"] = out["frames"]["digest"]
    say("segmentation again, OpenCV on one thread")
    seg["single_thread"] = vision.compare(pairs, opts.rounds, threads=1)
    images = [img for p in pairs for img in p]
    say("profiling extract()")
    seg["profile"] = {
        "stages": vision.stages(images, max(1, opts.rounds // 4)),
        "functions": vision.profile(images, opts.profile_calls),
    }
    out["segmentation"] = seg

    say("estimate and control step")
    out["estimate"] = loop.estimate_step(scenes[0], opts.estimate_calls)

    say(f"end to end: {opts.grasps_fast} grasp(s) at device time 0")
    e2e: dict[str, Any] = {"time_scale_0": loop.grasps(opts.grasps_fast, 0.0)}
    if opts.grasps_real > 0:
        say(f"end to end: {opts.grasps_real} grasp(s) at real speed (tens of seconds each)")
        e2e["time_scale_1"] = loop.grasps(opts.grasps_real, 1.0)
    else:
        e2e["time_scale_1"] = {"skipped": True, "reason": "--quick"}
    if opts.lift_sessions > 0:
        say(f"time to lift: {opts.lift_sessions} session(s) of two grasps at real speed")
        e2e["time_to_lift"] = speed.time_to_lift(opts.lift_sessions)
    else:
        e2e["time_to_lift"] = {"skipped": True, "reason": "--quick or --lift-sessions 0"}
    out["end_to_end"] = e2e

    say("growth with image size")
    sized: dict[tuple[int, int], list[frames.Pair]] = {}
    for w, h in frames.SIZES:
        if (w, h) == frames.SIZE:
            sized[(w, h)] = pairs[: opts.size_scenes]
            continue
        rend = {s.spec.seed: frames.size_renderers(s, w, h) for s in scenes[: opts.size_scenes]}
        sized[(w, h)] = [
            s.pair_at_size(w, h, rend[s.spec.seed]) for s in scenes[: opts.size_scenes]
        ]
    growth: dict[str, Any] = {"image_size": vision.by_size(sized, opts.size_rounds)}
    say(f"experiments: {opts.trials} trials x {opts.workers} workers")
    growth["experiments"] = loop.experiments(opts.trials, opts.workers, seed=opts.seed)
    out["growth"] = growth
    n_physics = min(9, min(opts.trials))
    say(f"world physics: {n_physics} trials on each backend")
    out["world_physics"] = loop.world_physics(n_physics, seed=opts.seed)

    close_section()
    out["machine"]["load_average_end"] = timing.load()
    out["machine"]["load_by_section"] = loads
    out["bench"]["duration_s"] = time.monotonic() - t_start
    return out


def finite(x: Any) -> Any:
    """The same structure with non-finite floats as None (JSON has no inf or NaN)."""
    if isinstance(x, dict):
        return {k: finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [finite(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
