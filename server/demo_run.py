"""``graspd demo``: the daemon on the embedded rig, then the demo of ``server.daemon.demo``.

What a visitor runs first. Each cycle prints what the controller did and, beside it, what
the simulator's truth says (read here, never by the controller): whether the object was
held after the grasp, and where it came to rest against where it was put.
"""

from __future__ import annotations

import asyncio
import math
import time

import numpy as np

from server.daemon.config import DaemonConfig
from server.daemon.demo import DemoCycle, DemoRecord, run_demo

ALONG_MM = 17.0
"""How far from the target along the gripper's axis the object may rest and still count
as put there: the jaws (34 mm long) hold it by their faces anywhere along them."""
ACROSS_MM = 8.0
"""... and across it: the coupled jaws centre it, but held off-centre along them it swings
round the axis through the jaws and may land up to about half its width aside."""
UPRIGHT_COS = math.cos(math.radians(10.0))


async def run(cycles: int, seed: int, time_scale: float | None) -> int:
    from server.composition import rig_factory
    from server.daemon.control import ControlService
    from server.daemon.supervisor import Supervisor

    cfg = DaemonConfig()
    cfg.rig.seed = seed
    if time_scale is not None:
        cfg.rig.time_scale = time_scale
    sup = Supervisor(cfg, build=rig_factory())
    ctl = ControlService(sup)
    ctl.install()
    t0 = time.monotonic()
    verdicts: list[bool] = []
    errors: list[float] = []
    try:
        await sup.start()
        while not sup.snapshot()["ready"]:
            if time.monotonic() - t0 > 120:
                print("graspd demo: the rig did not come up within 120 s")
                return 1
            await asyncio.sleep(0.05)
        print(f"graspd demo: the embedded rig is ready ({time.monotonic() - t0:.1f} s); "
              f"{cycles} cycles, seed {seed}", flush=True)  # fmt: skip
        rig = sup.rig
        assert rig is not None

        def on_cycle(c: DemoCycle) -> None:
            obj = rig.truth().objects[0]
            where = ""
            ok = False
            if c.target_mm is not None:
                tx, ty = c.target_mm[0], c.target_mm[1]
                dx, dy = obj.base_mm[0] - tx, obj.base_mm[1] - ty
                r = math.hypot(tx, ty)
                along, across = (dx * tx + dy * ty) / r, abs(dy * tx - dx * ty) / r
                d = math.hypot(dx, dy)
                upright = obj.rotation[2][2] >= UPRIGHT_COS
                ok = c.succeeded and obj.state == "resting" and upright
                ok = ok and abs(along) <= ALONG_MM and across <= ACROSS_MM
                errors.append(d)
                state = obj.state if upright else f"{obj.state}, not upright"
                where = (
                    f" at ({c.target_mm[0]:.0f}, {c.target_mm[1]:.0f}); truth: {state}, "
                    f"{d:.1f} mm from it ({along:+.1f} along, {across:.1f} across)"
                )
            verdicts.append(ok)
            reps = "" if c.repetitions is None else f" ({c.repetitions} repetitions)"
            print(f"cycle {c.cycle:>3}/{cycles}: grasp {c.grasp_outcome}{reps}, "
                  f"place {c.place_outcome}{where}  [{c.wall_s:.1f} s]"
                  + ("" if c.succeeded else f"  ({c.reason})"), flush=True)  # fmt: skip

        t1 = time.monotonic()
        record = await run_demo(ctl, DemoRecord(cycles, seed), on_cycle)
        took = time.monotonic() - t1
    finally:
        await ctl.close()
        await sup.close()
    done = sum(c.succeeded for c in record.results)
    print(f"summary: {done}/{cycles} cycles succeeded (held after the grasp, set down) in "
          f"{took:.0f} s ({took / max(1, len(record.results)):.1f} s a cycle); by the truth "
          f"{sum(verdicts)}/{cycles} resting upright within {ALONG_MM:.0f} mm along and "
          f"{ACROSS_MM:.0f} mm across the jaws of the target"
          + (f" (median {np.median(errors):.1f} mm, max {max(errors):.1f} mm)" if errors else ""),
          flush=True)  # fmt: skip
    return 0 if done == cycles else 1
