"""The demo finds the object again when it is not where the last cycle left it, and keeps
its spots off the way in past the post; judged by the simulator's truth."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from rig_support import embedded_daemon, fast_config

from server.daemon.demo import APPROACH_MM, DemoRecord, _approach_clear, run_demo
from server.pipeline.features import extract

SIDES = ("left", "right")


@pytest.fixture(name="rig")
async def rig_fixture():
    """The embedded rig at time scale 0, long reply timeouts (where things go is checked
    here, not how fast a loaded machine answers)."""
    cfg = fast_config()
    cfg.control.watchdog_stall_s = 60.0
    for name, dev in cfg.devices.items():
        cfg.devices[name] = dataclasses.replace(dev, timeout_s=10.0)
    async with embedded_daemon(cfg) as rig:
        yield rig


def test_a_spot_with_the_post_on_its_way_in_is_refused() -> None:
    post = [np.array([300.0, 0.0, 45.0])]
    ok = _approach_clear(post, 40.0)
    # Beyond the post from the base: the reference point, 40 mm before it, is at the post.
    assert not ok(np.array([342.0, 10.0, 0.0]))
    assert not ok(np.array([300.0 + APPROACH_MM, 0.0, 0.0]))
    # Beside it or before it, the way in passes clear.
    assert ok(np.array([300.0, 60.0, 0.0]))
    assert ok(np.array([255.0, 35.0, 0.0]))


async def test_the_demo_finds_the_object_again_where_no_head_looks(rig) -> None:
    sup, ctl = rig
    assert sup.rig is not None
    moved: list[tuple[float, float]] = []
    views: list[list[bool]] = []

    def knock(cycle) -> None:
        # After the first cycle, the object is moved (as a slip or a knock would) to the
        # other side of where it was first taken, away from where the heads now look.
        if cycle.cycle == 1 and cycle.target_mm is not None:
            x, y = 2 * 300.0 - cycle.target_mm[0], -cycle.target_mm[1]
            sup.rig.place_object(x, y, 0.0)
            moved.append((x, y))
            views.append([extract(sup.rig.render(s)[0]).obj is not None for s in SIDES])

    record = await run_demo(ctl, DemoRecord(2, seed=4), knock)
    assert moved, record.as_dict()
    first = record.results[0].target_mm
    assert first is not None and math.dist(first[:2], moved[0]) > 70.0
    assert views[0] == [False, False]  # out of both views where it was moved to
    assert [c.succeeded for c in record.results] == [True, True], record.as_dict()
    # The second grasp took it from where it was moved to (the truth: where it rests now
    # is the second cycle's spot, and nothing was left behind).
    truth = sup.rig.truth().objects[0]
    second = record.results[1].target_mm
    assert second is not None and truth.state == "resting"
    assert math.dist(truth.base_mm[:2], second[:2]) < 17.0


async def test_after_a_failed_cycle_the_arm_stands_back_out_of_the_views(rig) -> None:
    sup, ctl = rig
    assert sup.rig is not None
    arm = ctl.handles().arm
    start = [arm.pose()[k] for k in ("x_mm", "y_mm", "z_mm")]
    outcomes: list[str | None] = []

    def drop(cycle) -> None:
        outcomes.append(cycle.grasp_outcome)
        if cycle.cycle == 1:
            # The object gone from the table (the failed cycle's end, by hand): the next
            # grasp finds nothing, the arm goes back first.
            sup.rig.place_object(2000.0, 0.0, 0.0)

    await run_demo(ctl, DemoRecord(3, seed=1), drop)
    assert outcomes[1:] == ["lost_target", "lost_target"]  # twice not found: it stops
    here = [arm.pose()[k] for k in ("x_mm", "y_mm", "z_mm")]
    assert here == pytest.approx(start, abs=2.0)
    assert [extract(sup.rig.render(s)[0]).gripper for s in SIDES] == [None, None]
