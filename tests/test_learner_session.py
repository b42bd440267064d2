"""Adaptive across a session: the excitation the learner asks for, the daemon's warm start,
and its drop when the stand's encoders say the cameras moved."""

from __future__ import annotations

import asyncio

import numpy as np
from rig_support import embedded_daemon

from server.control.grasp import Outcome, excitation_step

AXIS = np.array([1.0, 0.0, 0.0])


def test_the_axis_part_goes_alone_when_it_is_long_enough() -> None:
    step = np.array([20.0, -10.0, -30.0])
    np.testing.assert_array_equal(excitation_step(step, AXIS), [20.0, 0.0, 0.0])
    along = np.array([20.0, 1.0, -1.0])  # along the axis already: as it is
    assert excitation_step(along, AXIS) is along
    back = np.array([-20.0, -10.0, -30.0])  # back, alone, only if the views have room
    np.testing.assert_array_equal(excitation_step(back, AXIS, room_mm=25.0), [-20.0, 0.0, 0.0])
    assert excitation_step(back, AXIS, room_mm=15.0) is back


def test_a_short_axis_part_waits_for_the_rest_then_probes_backward() -> None:
    sideways = np.array([3.0, -20.0, -25.0])
    assert excitation_step(sideways, AXIS) is sideways  # the rest first, no probe far off
    done = np.array([0.5, 0.4, -0.3])  # at the reference point by the estimate
    np.testing.assert_array_equal(excitation_step(done, AXIS), [-15.0, 0.0, 0.0])
    # ... as far back as the views leave room for, or not at all if that is too little.
    np.testing.assert_array_equal(excitation_step(done, AXIS, room_mm=9.0), [-9.0, 0.0, 0.0])
    assert excitation_step(done, AXIS, room_mm=3.0) is done


async def test_what_a_grasp_learnt_is_the_next_ones_warm_start_until_the_stand_moves() -> None:
    async with embedded_daemon() as (sup, ctl):
        record = ctl.start_grasp("adaptive")
        await asyncio.wait_for(ctl.wait(record.id), 90)
        assert record.outcome == Outcome.SUCCEEDED, record.reason
        learnt = ctl.model.a.copy()
        assert ctl.model.accepted >= 2 and ctl.model.confidence[0] > 0.8
        # The first grasp asked for a move along the axis alone (conf 0 at the start).
        moves = [np.array(r["command_mm"]) for r in record.repetitions if "command_mm" in r]
        assert any(np.linalg.norm(np.cross(m, record_axis(r))) < 1e-6
                   for m, r in zip(moves, record.repetitions, strict=False))  # fmt: skip

        await sup.devices["arm"].open_jaw()
        assert sup.rig is not None
        sup.rig.place_object(280.0, 0.0, 40.0)
        await sup.devices["arm"].move_to(220.0, 0.0, 110.0)
        second = ctl.start_grasp("adaptive")  # the same session: the learner carries over
        np.testing.assert_array_equal(ctl.model.a, learnt)
        assert ctl.model.accepted >= 2
        await ctl.cancel()

        await sup.devices["stand"].move_by(height_mm=1.0)
        third = ctl.start_grasp("adaptive")  # the cameras moved: back to the model
        assert ctl.model.accepted == 0
        np.testing.assert_array_equal(ctl.model.a, np.eye(3))
        await ctl.cancel()
        assert second.id != third.id


def record_axis(rep: dict) -> np.ndarray:
    """The gripper's axis at a repetition: radial from the base, as the arm points it."""
    x, y, _ = rep["arm_mm"]
    return np.array([x, y, 0.0]) / np.hypot(x, y)
