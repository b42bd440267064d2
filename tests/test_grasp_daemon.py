"""A grasp on the embedded simulated rig through the daemon's own loops and drivers."""

from __future__ import annotations

import asyncio
import dataclasses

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
    truth = sup.rig.truth()["object"]
    assert truth["held"] and not truth["knocked"]
    assert truth["base_mm"][2] > 40.0 + 30.0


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
    record = ctl.start_grasp()
    await asyncio.wait_for(ctl.wait(record.id), 60)
    assert record.outcome == Outcome.LOST_TARGET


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
    assert sup.rig.truth()["object"]["held"]
