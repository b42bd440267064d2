"""Contact physics (MuJoCo): the blind grasp holds what is between the jaws, a sweeping jaw
pushes, a jaw landing on the top knocks, opening lets go; the cameras see the result."""

from __future__ import annotations

import asyncio
import math
import time

import numpy as np
import pytest
from physics_support import (
    NOMINAL_O,
    Scene,
    ballistic_commands,
    ballistic_outcome,
    grasp_pose,
    mp,
    rig,
)
from rig_support import embedded_daemon, fast_config

from server.control.grasp import GraspParams, ballistic_plan
from server.control.loops import look
from server.daemon.control import ControlService
from server.devices.arm.base import ArmBase
from server.sim.geometry import box_corners
from server.sim.render import _cylinder_rings
from server.sim.rig import CAMERAS, SimRig
from server.sim.scene import LABEL_OBJECT_SIDE, LABEL_OBJECT_TOP, SceneObject

AWAY = "MP 250.0,0.0,200.0,0,0"  # the arm out of the cameras' way


@pytest.fixture(scope="module")
def commands() -> list[str]:
    return ballistic_commands()


@pytest.fixture(scope="module")
def grasp(commands: list[str]) -> tuple[np.ndarray, np.ndarray]:
    return asyncio.run(grasp_pose(commands))


async def settle_vergence(ctl: ControlService, max_moves: int = 8) -> int:
    """The vergence loop's moves until it settles."""
    verge = ctl.vergence
    for n in range(max_moves + 1):
        feats = await look(verge.rig, time.monotonic(), verge.params)
        if not await verge.step_once(feats):
            return n
    raise AssertionError(f"not settled in {max_moves} moves: {verge.last_error_px}")


def assert_drawn_at(r: SimRig, surface: np.ndarray) -> None:
    """Each camera's object pixels span the image of these surface points (where MuJoCo has
    the object), to 1.5 px. The heads are pointed at it first (a push can take it to the
    frame's edge; that the vergence loop follows it is a test of its own)."""
    r.initialize()
    for side in CAMERAS:
        _, lab = r.render(side, labels=True, noise=False)
        assert lab is not None
        vs, us = np.nonzero((lab == LABEL_OBJECT_TOP) | (lab == LABEL_OBJECT_SIDE))
        assert us.size > 20, f"{side}: the object is not in view"
        uv = r.world.camera(side).project(surface)
        seen = np.array([us.min(), vs.min(), us.max(), vs.max()], float)
        truth = np.concatenate([uv.min(axis=0), uv.max(axis=0)])
        assert np.abs(seen - truth).max() <= 1.5, f"{side}: drawn {seen}, MuJoCo {truth}"


def assert_seen_where_it_is(r: SimRig) -> None:
    """The cylinder, as above."""
    obj, pose = r.backend.objects[0], r.backend.object_pose(0)
    bottom, top = _cylinder_rings(
        pose.base_mm, obj.diameter_mm / 2, obj.height_mm, pose.rotation[:, 2], n=180
    )
    assert_drawn_at(r, np.vstack([bottom, top]))


async def test_a_centred_grasp_holds_and_lifts_the_cylinder(commands, grasp) -> None:
    outcome, scene, _ = await ballistic_outcome((0.0, 0.0, 0.0), commands, grasp)
    assert outcome == "held"
    status = scene.backend.object_status(0)
    assert status.contact is not None and status.contact.b.startswith("jaw")
    # The jaws stopped on it: the arm reports the opening physics left them at.
    assert scene.arm.jaw_opening_mm == pytest.approx(15.0, abs=0.6)


async def test_a_cylinder_whose_centre_is_past_the_jaws_end_is_not_held(commands, grasp) -> None:
    outcome, _, _ = await ballistic_outcome((20.0, 0.0, 0.0), commands, grasp)
    assert outcome != "held"


async def test_a_jaw_swept_through_the_object_moves_it_and_the_cameras_see_it() -> None:
    r = rig()
    scene = Scene(r)
    before = scene.base().copy()
    o = NOMINAL_O
    beside, across = o + np.array([0.0, -45.0, 6.0]), o + np.array([0.0, 45.0, 6.0])
    await scene.send(
        "NT", mp(beside + np.array([0.0, 0.0, 60.0])), "GW 32.0", mp(beside), mp(across)
    )
    moved = float(np.linalg.norm(scene.base() - before))
    assert moved > 5.0
    status = r.backend.object_status(0)
    assert status.state in ("pushed", "toppled", "fallen")
    assert status.contact is not None and status.contact.b in ("jaw_left", "jaw_right", "palm")
    await scene.send(mp(across + np.array([0.0, 0.0, 60.0])), AWAY)
    assert_seen_where_it_is(r)


async def test_a_descent_onto_its_top_knocks_it_and_the_cameras_see_it(commands, grasp) -> None:
    r = rig()
    # Its centre 2 mm inside a jaw's inner face on the way down (G_w = 32 mm): 5.5 mm of its
    # top under the jaw.
    outcome, scene, moved = await ballistic_outcome((0.0, 14.0, 0.0), commands, grasp, Scene(r))
    assert moved > 1.0  # displaced by the descent itself
    assert outcome in ("knocked", "pushed")
    assert r.truth().objects[0].state in ("pushed", "toppled", "fallen")
    await scene.send(AWAY)
    assert_seen_where_it_is(r)


async def test_a_held_object_released_over_the_table_ends_resting_on_it(commands, grasp) -> None:
    outcome, scene, _ = await ballistic_outcome((0.0, 0.0, 0.0), commands, grasp)
    assert outcome == "held"
    over_table = NOMINAL_O + np.array([60.0, 30.0, 40.0])
    await scene.send(mp(over_table), "GO")
    scene.backend.settle()
    status = scene.backend.object_status(0)
    pose = scene.backend.object_pose(0)
    assert status.state == "resting"
    assert status.contact is not None and status.contact.a == "jaws_opened"
    assert pose.base_mm[2] == pytest.approx(0.0, abs=0.5)  # on the table, upright
    assert pose.rotation[2, 2] > math.cos(math.radians(5))
    assert np.hypot(*(pose.base_mm[:2] - over_table[:2])) < 20.0


async def test_the_same_bytes_give_the_same_world_contact_for_contact(commands, grasp) -> None:
    runs = []
    for _ in range(2):
        outcome, scene, _ = await ballistic_outcome((-5.0, 5.0, 3.0), commands, grasp)
        pose = scene.backend.object_pose(0)
        runs.append((outcome, pose.base_mm.tolist(), pose.rotation.tolist(),
                     scene.backend.contacts(), scene.backend.object_status(0)))  # fmt: skip
    assert runs[0] == runs[1]


async def test_the_vergence_loop_follows_an_object_the_arm_pushed() -> None:
    cfg = fast_config()
    cfg.control.vergence_at_start = False  # stepped by hand below
    async with embedded_daemon(cfg) as (sup, ctl):
        assert sup.rig is not None
        await settle_vergence(ctl)
        before = np.array(sup.rig.truth().objects[0].centroid_mm)
        arm = sup.devices["arm"]
        assert isinstance(arm, ArmBase)
        o = before
        await arm.move_to(o[0], o[1] - 45.0, o[2] + 60.0)
        await arm.set_jaw(32.0)
        await arm.move_to(o[0], o[1] - 45.0, o[2] + 6.0)
        await arm.move_to(o[0], o[1] + 45.0, o[2] + 6.0)  # a jaw sweeps through it
        await arm.move_to(o[0], o[1] + 45.0, o[2] + 80.0)
        await arm.move_to(250.0, 0.0, 200.0)
        after = sup.rig.truth().objects[0]
        assert np.linalg.norm(np.array(after.centroid_mm) - before) > 5.0
        assert await settle_vergence(ctl) >= 1  # it had to follow
        for side in CAMERAS:
            err = ctl.vergence.last_error_px[side]
            assert err is not None and err <= 2.0


async def test_a_box_knocked_off_its_post_is_drawn_where_mujoco_has_it() -> None:
    r = rig()
    box = SceneObject(position=np.zeros(3), shape="box", size_mm=(16.0, 16.0, 24.0))
    scene = Scene(r)
    scene.place(np.array([300.0, 0.0, 40.0]), box)
    r.initialize()
    o = np.array([300.0, 0.0, 52.0])
    beside, across = o + np.array([0.0, -45.0, 10.0]), o + np.array([0.0, 45.0, 10.0])
    await scene.send("NT", mp(beside + np.array([0.0, 0.0, 60.0])), "GW 32.0", mp(beside))
    await scene.send(mp(across), mp(across + np.array([0.0, 0.0, 60.0])), AWAY)
    pose = r.backend.object_pose(0)
    assert r.backend.object_status(0).state in ("toppled", "fallen")
    corners = box_corners(pose.base_mm + pose.rotation[:, 2] * 12.0, pose.rotation,
                          np.array([8.0, 8.0, 12.0]))  # fmt: skip
    assert_drawn_at(r, corners)


@pytest.mark.parametrize(
    ("diameter_mm", "across_mm"), [(15.0, 0.0), (15.0, 6.0), (24.0, -3.0), (28.0, 4.0)]
)
async def test_the_way_over_the_object_leaves_it_where_it_stood(diameter_mm, across_mm) -> None:
    """The ballistic plan rises and moves over the object in one move only where the open
    jaws straddle it (a 15 or 24 mm cylinder in 32 mm jaws); a 28 mm one leaves too little
    room, so the arm rises first. Either way the object, off the plan's line by
    ``across_mm`` (up to 3 mm more than the approach's 1 mm tolerance: the plan's margin),
    is not touched on the way."""
    p = GraspParams()
    start = NOMINAL_O - p.d_x_mm * np.array([1.0, 0.0, 0.0])
    plan = ballistic_plan(start, NOMINAL_O - start, diameter_mm, p)
    assert (plan.rise is None) == (diameter_mm < 28.0)
    scene = Scene()
    obj = SceneObject(position=np.zeros(3), diameter_mm=diameter_mm)
    scene.place(NOMINAL_O + np.array([0.0, across_mm, -5.0]), obj)
    await scene.send("NT", mp(start + np.array([0.0, 0.0, 60.0])), mp(start))
    before = scene.base().copy()
    await scene.send(*[mp(t) for t in (plan.rise, plan.above) if t is not None])
    assert scene.status() == "resting"
    assert np.linalg.norm(scene.base() - before) < 0.5
