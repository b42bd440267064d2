"""A grasp on the embedded simulated rig through the daemon's own loops and drivers."""

from __future__ import annotations

import asyncio
import dataclasses
import math
import re
import time

import pytest
from rig_support import embedded_daemon, fast_config, wait_ready

from server.control.grasp import Outcome
from server.daemon.control import GraspBusy
from server.devices.errors import NotReady
from server.pipeline.features import extract


@pytest.fixture
async def daemon():
    cfg = fast_config()
    # A dead arm is found out in seconds, not the default 30.
    cfg.devices["arm"] = dataclasses.replace(cfg.devices["arm"], move_timeout_s=3.0)
    async with embedded_daemon(cfg) as rig:
        yield rig


@pytest.fixture
async def still_daemon():
    """The daemon with the heads left where they start: no vergence before a grasp, so what
    the cameras see at the start does not depend on how far vergence got (a race)."""
    cfg = fast_config()
    cfg.control = dataclasses.replace(cfg.control, vergence_at_start=False)
    async with embedded_daemon(cfg) as rig:
        yield rig


@pytest.mark.parametrize("method", ["adaptive", "paper"])
async def test_grasp_succeeds_and_the_object_is_held(daemon, method: str) -> None:
    sup, ctl = daemon
    assert sup.rig is not None
    record = ctl.start_grasp(method)
    with pytest.raises(GraspBusy):
        ctl.start_grasp(method)
    await asyncio.wait_for(ctl.wait(record.id), 60)
    assert record.outcome == Outcome.SUCCEEDED, record.reason
    assert 1 <= len(record.repetitions) <= 30
    assert record.repetitions[-1]["reached"]
    # The scorer's view (truth): the object really is in the jaws, lifted off its post.
    truth = sup.rig.truth().target
    assert truth is not None and truth.held
    assert truth.base_mm[2] > 40.0 + 30.0


async def test_grasp_refused_while_estopped(daemon) -> None:
    sup, ctl = daemon
    await sup.emergency_stop("test")
    with pytest.raises(NotReady):
        ctl.start_grasp()
    await sup.reset()
    await wait_ready(sup)
    record = ctl.start_grasp()
    await asyncio.wait_for(ctl.wait(record.id), 60)
    assert record.outcome == Outcome.SUCCEEDED, record.reason


async def test_fault_during_grasp_ends_it_faulted(daemon) -> None:
    sup, ctl = daemon
    assert sup.rig is not None
    sup.rig.set_fault("arm", "no_answer")
    record = ctl.start_grasp()
    await asyncio.wait_for(ctl.wait(record.id), 60)
    assert record.outcome == Outcome.FAULTED
    assert "arm" in (record.reason or "")
    assert sup.devices["arm"].fault is not None  # latched


async def test_lost_target_when_the_object_is_gone(daemon) -> None:
    sup, ctl = daemon
    assert sup.rig is not None
    sup.rig.place_object(2000.0, 0.0, 40.0)  # far outside both views
    phases: list[str] = []
    unsubscribe = ctl.subscribe(
        lambda kind, data: phases.append(data["phase"]) if kind == "grasp_phase" else None
    )
    record = ctl.start_grasp()
    await asyncio.wait_for(ctl.wait(record.id), 60)
    unsubscribe()
    assert record.outcome == Outcome.LOST_TARGET
    # The heads looked for it first, and the outcome says how far they looked.
    assert phases[0] == "acquiring" and "searching" not in phases
    assert re.fullmatch(r"the object was not found: the (left and right|left|right) head "
                        r"scanned \d+ poses", record.reason or ""), record.reason  # fmt: skip


async def test_the_gripper_is_searched_for_when_out_of_view(daemon) -> None:
    sup, ctl = daemon
    assert sup.rig is not None
    # Park the gripper high and to the side, out of both views.
    await sup.devices["arm"].move_to(150.0, 200.0, 300.0)
    seen = [extract(sup.rig.render(side)[0]).gripper for side in ("left", "right")]
    assert None in seen  # not seen in both images: the grasp must look for it
    record = ctl.start_grasp()
    await asyncio.wait_for(ctl.wait(record.id), 60)
    assert record.outcome == Outcome.SUCCEEDED, record.reason
    assert sup.rig.truth().objects[0].held


async def test_the_next_grasp_starts_its_search_where_the_gripper_was_last_seen(
    daemon, monkeypatch
) -> None:
    sup, ctl = daemon
    assert sup.rig is not None
    arm = sup.devices["arm"]
    moves: list[float] = []
    move_to = arm.move_to

    async def timed_move_to(*args, **kwargs):
        moves.append(time.time())
        return await move_to(*args, **kwargs)

    monkeypatch.setattr(arm, "move_to", timed_move_to)

    async def search_moves() -> int:
        """Absolute moves the grasp made before its first repetition: the search's."""
        moves.clear()
        record = ctl.start_grasp()
        await asyncio.wait_for(ctl.wait(record.id), 60)
        assert record.outcome == Outcome.SUCCEEDED, record.reason
        first = record.repetitions[0]["time"]
        n = sum(1 for t in moves if t < first)
        await arm.open_jaw()
        await move_to(250.0, 0.0, 200.0)  # home, out of both views
        sup.rig.place_object(300.0, 0.0, 40.0)
        return n

    cold = await search_moves()
    warm = [await search_moves() for _ in range(2)]
    assert cold >= 3, cold  # from home the gripper is in neither view: a search
    assert warm == [1, 1], (cold, warm)  # straight to where it was last seen
    # The stand moved: the cameras look elsewhere, the memory is dropped.
    await sup.devices["stand"].move_by(height_mm=1.0)
    ctl._new_loop("adaptive", None)
    assert ctl.search_memory.last_seen_mm is None


@pytest.mark.parametrize(
    ("where", "missing"),
    [((250.0, -100.0), 2), ((330.0, -80.0), 1), ((280.0, 90.0), 2)],
)
async def test_an_object_outside_the_views_is_found_and_grasped(
    still_daemon, where, missing
) -> None:
    sup, ctl = still_daemon
    assert sup.rig is not None
    sup.rig.place_object(*where, 40.0)
    feats = {side: extract(sup.rig.render(side)[0]) for side in ("left", "right")}
    # Outside both views at the start (or, the middle case, outside one).
    assert sum(f.obj is None for f in feats.values()) == missing
    phases: list[str] = []
    unsubscribe = ctl.subscribe(
        lambda kind, data: phases.append(data["phase"]) if kind == "grasp_phase" else None
    )
    record = ctl.start_grasp()
    await asyncio.wait_for(ctl.wait(record.id), 60)
    unsubscribe()
    assert record.outcome == Outcome.SUCCEEDED, record.reason
    assert phases[0] == "acquiring" and phases[-1] != "acquiring"
    truth = sup.rig.truth().objects[0]
    assert truth.held  # the object that was out of view, by the simulator's truth
    assert truth.base_mm[:2] == pytest.approx(list(where), abs=5.0)


async def test_a_grasp_that_closes_on_nothing_fails(daemon) -> None:
    """The object taken away from under the descending jaws (40 mm to the side, clear of
    them; not outward: from the cameras beyond it that looks much like a lift): no image
    shows it lifted (the closed jaws' stripes, merged into one oblong blob where it would
    be, are no object), so the grasp fails."""
    sup, ctl = daemon
    assert sup.rig is not None
    rig = sup.rig

    def take_away(kind: str, data: dict) -> None:
        if kind == "grasp_ballistic":
            x, y, z = rig.truth().objects[0].base_mm
            r = math.hypot(x, y)
            rig.place_object(x - 40 * y / r, y + 40 * x / r, z)

    ctl.subscribe(take_away)
    record = ctl.start_grasp("lsq")
    await asyncio.wait_for(ctl.wait(record.id), 60)
    assert record.outcome == Outcome.FAILED, record.reason
    assert "not held after the lift" in (record.reason or "")
    truth = rig.truth().target
    assert truth is not None and not truth.held
