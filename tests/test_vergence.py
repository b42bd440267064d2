"""Vergence on the embedded simulated rig: it learns its gains and keeps the object centred."""

from __future__ import annotations

import math
import time

import pytest
from rig_support import embedded_daemon, fast_config

from server.control.loops import look
from server.daemon.control import ControlService


@pytest.fixture
async def rig():
    cfg = fast_config()
    cfg.control.vergence_at_start = False  # the test steps it by hand
    async with embedded_daemon(cfg) as daemon:
        yield daemon


async def _moves_to_settle(ctl: ControlService, max_moves: int = 8) -> int:
    verge = ctl.vergence
    for n in range(max_moves + 1):
        feats = await look(verge.rig, time.monotonic(), verge.params)
        if not await verge.step_once(feats):
            return n
    raise AssertionError(f"not settled in {max_moves} moves: {verge.last_error_px}")


@pytest.mark.parametrize(("side", "pan_deg", "tilt_deg"), [("left", 10, 0), ("right", -6, 8)])
async def test_settles_from_10_degrees_off_within_3_moves(rig, side, pan_deg, tilt_deg) -> None:
    sup, ctl = rig
    await _moves_to_settle(ctl)  # start centred, gains learnt from nothing
    unit = sup.devices[f"ptu_{side}"]
    await unit.move_by(math.radians(pan_deg), math.radians(tilt_deg))
    n = await _moves_to_settle(ctl)
    assert 1 <= n <= 3
    err = ctl.vergence.last_error_px[side]
    assert err is not None and err <= ctl.vergence.controllers[side].pan.deadband_px


async def test_a_fresh_head_settles_within_3_moves_of_learning(rig) -> None:
    sup, ctl = rig
    unit = sup.devices["ptu_left"]
    await unit.move_by(math.radians(10), 0.0)
    # Its gain starts from a guess (no intrinsics): the first move teaches it.
    assert ctl.vergence.controllers["left"].pan.learnt == 0
    n = await _moves_to_settle(ctl)
    assert 1 <= n <= 3
    assert ctl.vergence.controllers["left"].pan.learnt >= 1


async def test_keeps_tracking_a_moving_object(rig) -> None:
    sup, ctl = rig
    assert sup.rig is not None
    await _moves_to_settle(ctl)
    x, y, z = 300.0, 0.0, 40.0
    for k in range(5):
        y += 15.0 if k % 2 == 0 else -25.0
        x += 10.0
        sup.rig.place_object(x, y, z)
        n = await _moves_to_settle(ctl)
        assert n <= 3
        for side in ("left", "right"):
            err = ctl.vergence.last_error_px[side]
            assert err is not None and err <= 2.0


def test_the_scan_covers_rings_nearest_first_inside_the_limits() -> None:
    from server.control.vergence import scan_pattern

    step = (0.3, 0.2)
    poses = scan_pattern((0.0, 0.0), step, {"pan": (-1.0, 1.0), "tilt": (-0.5, 0.3)}, rings=3)
    assert len(set(poses)) == len(poses) and (0.0, 0.0) not in poses
    assert all(-1.0 <= p <= 1.0 and -0.5 <= t <= 0.3 for p, t in poses)
    rings = [round(max(abs(p) / step[0], abs(t) / step[1])) for p, t in poses]
    assert rings == sorted(rings) and rings[0] == 1
    # Every pose of ring 1 that the limits allow, then ring 2's: no hole in the coverage.
    grid = {(i, j) for i in range(-3, 4) for j in range(-3, 4)
            if (i, j) != (0, 0) and -1.0 <= 0.3 * i <= 1.0 and -0.5 <= 0.2 * j <= 0.3}  # fmt: skip
    found = {(round(p / step[0]), round(t / step[1])) for p, t in poses}
    assert found == grid


def test_the_field_of_view_follows_the_learnt_gain() -> None:
    from server.control.vergence import CameraVergence

    v = CameraVergence()
    width, height = v.field_of_view_rad()
    assert width == pytest.approx(768 / 1500) and height == pytest.approx(576 / 1500)
    v.pan.observe(0.01, 20.0)  # 2000 px/rad measured
    assert v.field_of_view_rad()[0] == pytest.approx(768 / 2000)


def test_an_aim_holds_the_object_off_centre_and_clearing_it_restores_the_fixation() -> None:
    from server.control.vergence import CameraVergence

    v = CameraVergence()
    v.aim_px = (-50.0, -100.0)  # the object 100 px above the centre, the gripper below
    assert v.step((334.0, 188.0)) == (0.0, 0.0) and v.error_px((334.0, 188.0)) == 0.0
    dpan, dtilt = v.step((384.0, 288.0))  # at the centre: the head turns to put it there
    assert dpan == pytest.approx(-50.0 / 1500) and dtilt == pytest.approx(-100.0 / 1500)
    v.aim_px = (0.0, 0.0)
    assert v.step((384.0, 288.0)) == (0.0, 0.0)
