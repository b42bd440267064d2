"""The demo: pick the object, set it down at a random free spot in view, again, N times.

Only what the controller knows chooses the spots (``place.free_spot``): near where the
first grasp found the object, so the cameras that looked there still see it; away from
where it stood raised (a post the controller took it from stays there) and from where it
is picked now, and with the post off the next grasp's way in; every pose of the put-down
inside the arm's workspace. After a failed cycle, or when a head sees no object, the arm
stands back and the heads look where they held it first (every spot is near there), so
the next grasp's acquisition scan finds it again. While the demo runs it alone starts grasps
and places (others get 409 ``demo_running``); a cancel or an e-stop ends it.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import time
import uuid
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from server.control.grasp import Outcome
from server.control.place import free_spot
from server.daemon.control import (
    ControlService,
    DemoBusy,
    GraspBusy,
    NothingHeld,
    ObjectHeld,
)
from server.devices.errors import LimitError, NotReady

log = logging.getLogger("graspd.demo")

RAISED_MM = 10.0
"""An object whose base the grasp found this far above the table stood on something."""
APPROACH_MM = 70.0
"""The way in to an object on the table, back from it toward the base: D_x (40 mm) and
half the jaws' length beyond P (17 mm), a margin besides. A post standing there would be
met by the jaws on the way in (seen: the grasp after fails, the object thrown)."""
SPOT_CLEAR_MM = 40.0
"""... and how far beside that way a post must stand (``free_spot``'s own clearance)."""
PARK_Z_MM = 200.0
"""After a failed cycle the arm waits at least this high (the embedded rig's home)."""


@dataclass
class DemoCycle:
    cycle: int
    grasp: str | None = None
    grasp_outcome: str | None = None
    repetitions: int | None = None
    place: str | None = None
    place_outcome: str | None = None
    target_mm: list[float] | None = None
    reason: str | None = None
    wall_s: float = 0.0

    @property
    def succeeded(self) -> bool:
        return self.grasp_outcome == Outcome.SUCCEEDED and self.place_outcome == "placed"


@dataclass
class DemoRecord:
    cycles: int
    seed: int | None = None
    id: str = field(default_factory=lambda: uuid.uuid4().hex[:12])
    state: str = "running"
    results: list[DemoCycle] = field(default_factory=list)
    started: float = field(default_factory=time.time)
    ended: float | None = None

    def as_dict(self) -> dict[str, Any]:
        done = sum(c.succeeded for c in self.results)
        return {
            "id": self.id, "cycles": self.cycles, "seed": self.seed, "state": self.state,
            "succeeded": done, "ran": len(self.results), "started": self.started,
            "ended": self.ended, "results": [asdict(c) for c in self.results],
        }  # fmt: skip


OnCycle = Callable[[DemoCycle], None]


def _reachable(control: ControlService) -> Callable[[np.ndarray], bool]:
    def ok(spot: np.ndarray) -> bool:
        try:
            control.check_place((float(spot[0]), float(spot[1]), float(spot[2])))
        except LimitError:
            return False
        return True

    return ok


def _approach_clear(avoid: list[np.ndarray], clear_mm: float) -> Callable[[np.ndarray], bool]:
    """Whether the next grasp's way in to a spot keeps ``clear_mm`` from every point of
    ``avoid`` (the posts it took objects from): the gripper comes from the base's side,
    its reference point D_x before the object and its jaws reaching half their length
    beyond P, low where the object lies on the table."""

    def ok(spot: np.ndarray) -> bool:
        r = float(np.hypot(spot[0], spot[1]))
        if r < 1e-9:
            return False
        u = np.asarray(spot[:2], float) / r
        for p in avoid:
            d = np.asarray(p[:2], float) - spot[:2]
            t = min(max(-float(d @ u), 0.0), APPROACH_MM)
            if float(np.hypot(*(d + t * u))) < clear_mm:
                return False
        return True

    return ok


def free_spot_near(
    control: ControlService,
    around: np.ndarray,
    avoid: list[np.ndarray] | None = None,
    rng: np.random.Generator | None = None,
) -> tuple[float, float, float] | None:
    """A free spot on the table near ``around``, away from it and from ``avoid``."""
    rng = rng if rng is not None else np.random.default_rng()
    spot = free_spot(rng, around, [*(avoid or []), around], _reachable(control))
    return None if spot is None else (float(spot[0]), float(spot[1]), 0.0)


async def _place(
    control: ControlService, cycle: DemoCycle, rng: np.random.Generator, avoid: list[np.ndarray],
    around: np.ndarray,
) -> None:  # fmt: skip
    grip = control.grip
    assert grip is not None
    reachable, clear = _reachable(control), _approach_clear(avoid, SPOT_CLEAR_MM)
    spot = free_spot(rng, around, [*avoid, grip.o_mm], lambda s: reachable(s) and clear(s))
    if spot is None:
        cycle.place_outcome, cycle.reason = "no_spot", "no free spot found in reach"
        return
    cycle.target_mm = [round(float(v), 1) for v in spot]
    place = control.start_place((float(spot[0]), float(spot[1]), float(spot[2])), demo=True)
    cycle.place = place.id
    await control.wait_place(place.id)
    _cancelled()
    cycle.place_outcome, cycle.reason = place.outcome, place.reason


def _cancelled() -> None:
    """Raise if the demo was cancelled while it waited (the service's waits swallow it)."""
    task = asyncio.current_task()
    if task is not None and task.cancelling():
        raise asyncio.CancelledError


@dataclass
class Bearings:
    """What the demo keeps between cycles to find the object again, all the controller's
    own: the heads' angles when the first grasp held the object (verged on it: every spot
    is near there, so a head turned back there sees it), and where the arm stood when the
    demo began (clear of the table and of both views)."""

    park_mm: np.ndarray
    heads: dict[str, tuple[float, float]] | None = None


async def _recover(control: ControlService, bearings: Bearings, failed: bool) -> None:
    """Before a grasp, after a failed cycle or with a head that sees no object: the arm
    goes up and back to where it stood (near the object it may hide it from a head, or
    merge with it in the image, wherever the head turns), and the heads look where they
    held the object first; the grasp's acquisition scan starts from there if need be."""
    vergence = control.vergence
    lost = any(e is None for e in vergence.last_error_px.values())  # a head sees no object
    if not (failed or lost):
        return
    arm = control.handles().arm
    pose = arm.pose()
    if pose["x_mm"] is not None and pose["y_mm"] is not None and pose["z_mm"] is not None:
        x, y, z = float(pose["x_mm"]), float(pose["y_mm"]), float(pose["z_mm"])
        # Straight up first, as high as the arm reaches there (up to the park's height).
        ups = [u for u in np.linspace(float(bearings.park_mm[2]), z, 8) if u > z + 5.0]
        up = next((u for u in ups if arm.reachable(x, y, u)[0]), None)
        if up is not None:
            await arm.move_to(x, y, up)
    await arm.move_to(*(float(v) for v in bearings.park_mm))
    control.search_memory.forget()  # seen there before; the object has moved since
    if bearings.heads is not None:
        await vergence.look_toward(bearings.heads)


async def _cycle(
    control: ControlService, cycle: DemoCycle, rng: np.random.Generator, avoid: list[np.ndarray],
    around: np.ndarray | None, bearings: Bearings, failed: bool,
) -> np.ndarray | None:  # fmt: skip
    """One grasp and put-down; returns the spots' centre (the first grasp's O)."""
    if control.grip is None:
        await _recover(control, bearings, failed)
        grasp = control.start_grasp(demo=True)
        cycle.grasp = grasp.id
        await control.wait(grasp.id)
        _cancelled()
        cycle.grasp_outcome, cycle.reason = str(grasp.outcome), grasp.reason
        cycle.repetitions = len(grasp.repetitions)
    else:  # held already (an earlier cycle's place did not happen): put it down
        cycle.grasp_outcome = Outcome.SUCCEEDED
    grip = control.grip
    if grip is None:
        return around
    if bearings.heads is None:  # held: the heads verge on it
        bearings.heads = {s: p.angles() for s, p in control.handles().ptus.items()}
    if around is None:
        around = grip.o_mm.copy()
        base_z = float(grip.p_mm[2]) - grip.base_below_p_mm
        if base_z > RAISED_MM:  # it stood on something, which stays there
            avoid.append(grip.o_mm.copy())
    await _place(control, cycle, rng, avoid, around)
    return around


async def run_demo(
    control: ControlService, record: DemoRecord, on_cycle: OnCycle | None = None
) -> DemoRecord:
    rng = np.random.default_rng(record.seed)
    avoid: list[np.ndarray] = []
    around: np.ndarray | None = None
    pose = control.handles().arm.pose()
    park = [pose[k] for k in ("x_mm", "y_mm", "z_mm")]
    bearings = Bearings(np.array([float(v or 0.0) for v in park]))
    bearings.park_mm[2] = max(float(bearings.park_mm[2]), PARK_Z_MM)
    try:
        for k in range(1, record.cycles + 1):
            cycle = DemoCycle(k)
            t0 = time.monotonic()
            record.results.append(cycle)
            failed = len(record.results) > 1 and not record.results[-2].succeeded
            try:
                around = await _cycle(control, cycle, rng, avoid, around, bearings, failed)
            except (NotReady, GraspBusy, ObjectHeld, NothingHeld, LimitError) as e:
                # Refused (an e-stop, a fault, someone else's motion): the demo ends here.
                cycle.reason = str(e)
                record.state = "stopped"
            cycle.wall_s = round(time.monotonic() - t0, 2)
            log.info(
                "demo=%s cycle=%d grasp=%s place=%s target_mm=%s wall_s=%.1f", record.id, k,
                cycle.grasp_outcome, cycle.place_outcome, cycle.target_mm, cycle.wall_s,
            )  # fmt: skip
            if on_cycle is not None:
                on_cycle(cycle)
            lost = [c.grasp_outcome for c in record.results[-2:]] == ["lost_target"] * 2
            if lost:  # twice not found: the object is gone (knocked out of reach)
                record.state = "stopped"
            if record.state == "stopped":
                break
    except asyncio.CancelledError:
        record.state = "cancelled"
        raise
    finally:
        if record.state == "running":
            record.state = "done"
        record.ended = time.time()
    return record


def start_demo(control: ControlService, cycles: int, seed: int | None = None) -> DemoRecord:
    """Start the demo as a task of the control service (409 while a grasp, place or demo
    runs; the grasp's own refusals apply to each cycle)."""
    if control.demo_task is not None and not control.demo_task.done():
        raise DemoBusy("the demo is running already")
    if control.running is not None or control.placing is not None:
        raise DemoBusy("a grasp or a place is running: wait for it or cancel it")
    control.require_ready()
    record = DemoRecord(cycles, seed)
    control.demo = record

    async def run() -> None:
        with contextlib.suppress(asyncio.CancelledError):
            await run_demo(control, record)

    control.demo_task = asyncio.create_task(run(), name=f"demo-{record.id}")
    return record
