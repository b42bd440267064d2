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
