"""The world's seam: one backend owns the state, the emulators drive it, the rig's task
surface (initialize, disturb, truth) and per-component seeds."""

from __future__ import annotations

import json

import numpy as np
import pytest

from server.sim.clock import SimClock
from server.sim.kinematic import KinematicBackend
from server.sim.motion import Move
from server.sim.rig import SimRig
from server.sim.task import BumpPtu, DisplaceCarriage, MoveObject, MoveStand, component_seeds


class Recording(KinematicBackend):
    """A kinematic world that records the instants it is advanced through."""

    def __init__(self, clock: SimClock) -> None:
        super().__init__(clock)
        self.steps: list[float] = []

    def advance(self, dt: float) -> None:
        self.steps.append(dt)
        super().advance(dt)


def test_moves_on_several_axes_start_together_and_end_at_once_at_time_scale_0() -> None:
    world = Recording(SimClock(0.0))
    a, b = world.joint("a"), world.joint("b")
    world.move([Move(a, 10.0, 5.0), Move(b, 4.0, 1.0)])
    assert a.move.t0 == b.move.t0 == 0.0  # one instant, not one after the other
    assert a.position() == 10.0 and b.position() == 4.0 and not b.moving()
    assert world.t == pytest.approx(4.0)  # the world went through the slower move's time
    assert world.joint_positions() == {"a": 10.0, "b": 4.0}


def test_joint_names_are_unique_in_a_world() -> None:
    world = KinematicBackend(SimClock(0.0))
    world.joint("arm.j1")
    with pytest.raises(ValueError, match="already exists"):
        world.joint("arm.j1")


def test_the_rig_emulators_are_front_ends_over_one_backend() -> None:
    rig = SimRig(seed=3, time_scale=0.0)
    names = set(rig.backend.joint_positions())
    assert {"ptu_left.pan", "ptu_right.tilt", "stand.z", "arm.j1", "arm.jaw"} <= names
    pose = rig.backend.gripper_pose()
    assert pose is not None
    assert np.allclose(pose.position, rig.arm.gripper_pose().position)


def test_component_seeds_are_independent_and_reproducible() -> None:
    a, b = component_seeds(5), component_seeds(5)
    draws = {k: np.random.default_rng(s).integers(0, 1 << 62) for k, s in a.items()}
    assert draws == {k: np.random.default_rng(s).integers(0, 1 << 62) for k, s in b.items()}
    assert len(set(draws.values())) == len(draws)
    other = np.random.default_rng(component_seeds(6)["arm"]).integers(0, 1 << 62)
    assert other != draws["arm"]


def test_disturbances_change_the_truth_and_nothing_else() -> None:
    rig = SimRig(seed=1, time_scale=0.0)
    rig.initialize()
    before = rig.truth()
    rig.disturb(MoveStand(x_mm=before.stand.x_mm + 30.0))
    assert rig.truth().stand.x_mm == pytest.approx(before.stand.x_mm + 30.0)
    rig.disturb(DisplaceCarriage(0, 120.0))
    assert rig.truth().stand.axes_mm[0] == pytest.approx(120.0)
    rig.disturb(BumpPtu("left", 3.0, 0.0))
    assert rig.truth().ptu["left"][0] == pytest.approx(before.ptu["left"][0] + np.radians(3.0))
    rig.disturb(MoveObject(290.0, 10.0, 35.0))
    target = rig.truth().target
    assert target is not None
    assert target.base_mm == pytest.approx((290.0, 10.0, 35.0), abs=0.1)  # settled on its post
    assert target.state == "resting" and target.contact is None


def test_a_named_disturbance_is_drawn_from_the_rigs_own_generator() -> None:
    applied = [SimRig(seed=9, time_scale=0.0).disturb("object_moved") for _ in range(2)]
    assert applied[0] == applied[1]
    assert isinstance(applied[0], MoveObject)
    with pytest.raises(ValueError, match="unknown disturbance"):
        SimRig(seed=9, time_scale=0.0).disturb("earthquake")


def test_truth_is_typed_and_serialises_as_the_api_always_named_it() -> None:
    rig = SimRig(seed=2, time_scale=0.0)
    truth = rig.truth()
    data = json.loads(json.dumps(truth.as_dict()))
    assert data["object"]["base_mm"] == pytest.approx([300.0, 0.0, 40.0], abs=0.01)  # on its post
    assert data["object"]["held"] is False
    assert data["objects"][0]["state"] == "resting"
    assert set(data) >= {"gripper", "cameras", "stand", "ptu"}
    assert data["cameras"]["left"]["intrinsics"]["fx"] == truth.cameras["left"].intrinsics.fx
