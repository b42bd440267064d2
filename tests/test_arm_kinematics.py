"""The arm's nominal kinematics and the simulated arm's quantisation and kinematic errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

from server.devices.arm.kinematics import ArmGeometry, Workspace, fk, ik, in_workspace
from server.sim.arm import (
    ENCODER_STEP_RAD,
    FULL_STRETCH_RESOLUTION_MM,
    ArmTruth,
    KinematicErrors,
    positioning_resolution,
)

GEOM = ArmGeometry()
UNBOUNDED = Workspace(r_min_mm=0, r_max_mm=999, yaw_max_deg=180, z_max_mm=999)


def solve(pose: np.ndarray | tuple[float, ...]) -> np.ndarray:
    joints = ik(GEOM, *pose)
    assert joints is not None, pose
    return joints


def workspace_poses(n: int, seed: int = 0, tilt: bool = True) -> list[np.ndarray]:
    """Random reachable poses across the workspace."""
    rng = np.random.default_rng(seed)
    poses: list[np.ndarray] = []
    while len(poses) < n:
        r, yaw, z = rng.uniform(150, 440), rng.uniform(-2.5, 2.5), rng.uniform(20, 300)
        pitch = rng.uniform(-0.6, 0.3) if tilt else 0.0
        roll = rng.uniform(-3.0, 3.0) if tilt else 0.0
        pose = np.array([r * math.cos(yaw), r * math.sin(yaw), z, pitch, roll])
        if in_workspace(GEOM, pose)[0]:
            poses.append(pose)
    return poses


def test_fk_inverts_ik_across_the_workspace() -> None:
    for pose in workspace_poses(300):
        joints = ik(GEOM, *pose)
        assert joints is not None
        np.testing.assert_allclose(fk(GEOM, joints), pose, atol=1e-9)


def test_reach_at_table_height_covers_the_experiment() -> None:
    # At z = 50 mm with a level gripper, radii 150-420 mm must all be reachable.
    for r in range(150, 421, 5):
        for yaw in (-1.0, 0.0, 1.0):
            pose = (r * math.cos(yaw), r * math.sin(yaw), 50.0, 0.0, 0.0)
            assert in_workspace(GEOM, pose)[0], (r, yaw, in_workspace(GEOM, pose)[1])


def test_home_joints_give_the_documented_frame() -> None:
    # Straight and level along x: P at full stretch, at shoulder height, gripper level.
    np.testing.assert_allclose(fk(GEOM, np.zeros(5)), [500.0, 0.0, 250.0, 0.0, 0.0])
    # Base yaw turns the arm toward +y; a pitched-down wrist lowers P.
    x, y, z, pitch, _ = fk(GEOM, np.array([math.pi / 2, 0.0, 0.0, -math.pi / 2, 0.0]))
    assert (x, y, z, pitch) == pytest.approx((0.0, 400.0, 150.0, -math.pi / 2), abs=1e-9)


@pytest.mark.parametrize(
    ("pose", "reason"),
    [
        ((700.0, 0.0, 100.0, 0.0, 0.0), "beyond reach"),
        ((0.2, 0.0, 100.0, 0.0, 0.0), "yaw axis"),
        ((60.0, 0.0, 260.0, 0.0, 0.0), "shoulder"),
        ((-300.0, 20.0, 100.0, 0.0, 0.0), "base yaw"),
        ((140.0, 0.0, 50.0, 0.0, 0.0), "wrist pitch"),
        ((300.0, 0.0, 100.0, 0.0, math.radians(200)), "wrist roll"),
    ],
)
def test_unreachable_poses_have_no_solution(pose: tuple[float, ...], reason: str) -> None:
    assert ik(GEOM, *pose) is None
    ok, why = in_workspace(GEOM, pose, UNBOUNDED)
    assert not ok
    assert reason in why


@pytest.mark.parametrize(
    ("pose", "reason"),
    [
        ((300.0, 0.0, 10.0, 0.0, 0.0), "table clearance"),
        ((300.0, 0.0, 450.0, 0.0, 0.0), "workspace top"),
        ((100.0, 0.0, 100.0, 0.0, 0.0), "inside the minimum"),
        ((470.0, 0.0, 250.0, 0.0, 0.0), "beyond the maximum"),
        ((-250.0, 100.0, 100.0, 0.0, 0.0), "heading"),
        ((300.0, math.nan, 100.0, 0.0, 0.0), "non-finite"),
    ],
)
def test_workspace_refuses_with_a_reason(pose: tuple[float, ...], reason: str) -> None:
    ok, why = in_workspace(GEOM, pose)
    assert not ok
    assert reason in why


def test_resolution_at_full_stretch_is_about_3_5_mm() -> None:
    # Sample configurations close to full stretch (arm straight and level, any heading)
    # and measure the largest displacement of P that a single count of one joint causes.
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(200):
        q = np.array([rng.uniform(-2.5, 2.5), *rng.uniform(-0.01, 0.0, 3), 0.0])
        q[1] = abs(q[1])
        base = fk(GEOM, q)[:3]
        for j in range(5):
            step = np.zeros(5)
            step[j] = ENCODER_STEP_RAD
            worst = max(worst, float(np.linalg.norm(fk(GEOM, q + step)[:3] - base)))
    assert worst == pytest.approx(3.49, abs=0.02)
    assert abs(FULL_STRETCH_RESOLUTION_MM - worst) < 0.02
    assert 3.3 < FULL_STRETCH_RESOLUTION_MM < 3.7


def test_resolution_is_better_close_to_the_base() -> None:
    near = [p for p in workspace_poses(400, seed=2, tilt=False) if math.hypot(*p[:2]) < 200]
    far = [p for p in workspace_poses(400, seed=3, tilt=False) if math.hypot(*p[:2]) > 420]
    assert len(near) > 10 and len(far) > 10
    res_near = [positioning_resolution(GEOM, solve(p)) for p in near]
    res_far = [positioning_resolution(GEOM, solve(p)) for p in far]
    assert max(res_near) < 2.3
    assert min(res_far) > 2.8
    # Nowhere in the workspace is it worse than at full stretch.
    everywhere = [positioning_resolution(GEOM, solve(p)) for p in workspace_poses(300)]
    assert max(everywhere) <= FULL_STRETCH_RESOLUTION_MM + 1e-9


def test_quantised_targets_land_within_the_resolution() -> None:
    # Rounding every joint to its nearest count moves P by less than the local figure,
    # and by more than nothing: the arm cannot sit exactly anywhere.
    truth = ArmTruth(GEOM, seed=0, kin_error_scale=0.0)
    errors = []
    for pose in workspace_poses(300, seed=4):
        joints = ik(GEOM, *pose)
        assert joints is not None
        err = float(np.linalg.norm(truth.reported_pose(joints)[:3] - pose[:3]))
        assert err <= positioning_resolution(GEOM, joints) * 1.5
        errors.append(err)
    assert 0.3 < float(np.mean(errors)) < 2.5


def test_kinematic_errors_are_small_seeded_and_bounded() -> None:
    a, b = KinematicErrors.sample(7), KinematicErrors.sample(7)
    assert a == b
    assert a != KinematicErrors.sample(8)
    assert all(abs(v) <= 1.0 for v in a.link_mm)
    assert all(abs(v) <= math.radians(0.2) for v in a.zero_offsets_rad)
    assert KinematicErrors.sample(7, scale=0.0).link_mm == (0.0, 0.0, 0.0, 0.0)


def test_reported_pose_differs_slightly_from_the_truth() -> None:
    gaps = []
    for seed in range(5):
        truth = ArmTruth(GEOM, seed=seed)
        for pose in workspace_poses(40, seed=seed):
            enc = truth.quantise(solve(pose))
            gaps.append(
                float(np.linalg.norm(truth.true_pose(enc)[:3] - truth.reported_pose(enc)[:3]))
            )
    assert 0.2 < float(np.mean(gaps)) < 4.0
    assert max(gaps) < 8.0
    # Without errors and quantisation the truth is the nominal model.
    ideal = ArmTruth(GEOM, kin_error_scale=0.0, quantise=False)
    pose = np.array([300.0, 40.0, 80.0, -0.2, 0.3])
    q = ik(GEOM, *pose)
    assert q is not None
    np.testing.assert_allclose(ideal.true_pose(q), pose, atol=1e-9)
    np.testing.assert_allclose(ideal.reported_pose(q), pose, atol=1e-9)


def test_gripper_pose_points_radially() -> None:
    truth = ArmTruth(GEOM, seed=3)
    q = truth.quantise(solve((200.0, 200.0, 60.0, 0.0, 0.0)))
    g = truth.gripper_pose(q, 25.0)
    assert g.yaw == pytest.approx(math.atan2(g.position[1], g.position[0]), abs=1e-9)
    assert g.yaw == pytest.approx(math.pi / 4, abs=0.01)
    assert g.opening_mm == 25.0
    np.testing.assert_allclose(np.linalg.norm(g.axis()), 1.0)
    # At roll 0 the jaws open sideways: horizontal and perpendicular to the gripper axis.
    assert abs(float(np.dot(g.jaw_normal(), g.axis()))) < 1e-9
    assert abs(g.jaw_normal()[2]) < 0.01
