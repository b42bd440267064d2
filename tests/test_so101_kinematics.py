"""The SO-101's nominal model against the published URDF's own joint chain, and its inverse."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from server.devices.arm.so101 import kinematics as kin
from server.devices.arm.so101.config import So101Config
from server.devices.arm.so101.search import search_poses

# The joint origins (xyz m, rpy rad) of TheRobotStudio/SO-ARM100
# Simulation/SO101/so101_new_calib.urdf, pan to wrist roll, each rotating about its z.
URDF_JOINTS = (
    ((0.0207909, -0.0230745, 0.0948817), (-3.14159, 6.03684e-16, 1.5708)),
    ((-0.0303992, -0.0182778, -0.0542), (-1.5708, -1.5708, 0.0)),
    ((-0.11257, -0.028, 0.0), (0.0, 0.0, 1.5708)),
    ((-0.1349, 0.0052, 0.0), (0.0, 0.0, -1.5708)),
    ((0.0, -0.0611, 0.0181), (1.5708, -9.38083e-08, 3.14159)),
)
PAN_XY_MM = np.array([20.7909, -23.0745])
G = kin.So101Geometry()


def _rpy(r: float, p: float, y: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (f(a) for a in (r, p, y) for f in (math.cos, math.sin))
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def urdf_p(q_urdf: np.ndarray) -> np.ndarray:
    """P by the URDF's chain: ``p_beyond_roll_mm`` along the roll axis past the roll joint,
    which points away from the wrist (the gripper frame's -z), in R (mm)."""
    m = np.eye(4)
    for (xyz, rpy), q in zip(URDF_JOINTS, q_urdf, strict=True):
        t = np.eye(4)
        t[:3, :3], t[:3, 3] = _rpy(*rpy), xyz
        rz = np.eye(4)
        rz[:3, :3] = _rpy(0.0, 0.0, float(q))
        m = m @ t @ rz
    p = m[:3, 3] * 1000 - m[:3, 2] * G.p_beyond_roll_mm
    # URDF base -> R: origin under the pan axis, x = the URDF's -y (the arm's zero heading),
    # y = the URDF's x.
    return np.array([-(p[1] - PAN_XY_MM[1]), p[0] - PAN_XY_MM[0], p[2]])


def test_zero_pose_is_the_urdfs() -> None:
    q = kin.from_urdf(np.zeros(5))
    pose = kin.fk(G, q)
    np.testing.assert_allclose(pose[:3], urdf_p(np.zeros(5)), atol=0.3)
    assert pose[3] == pytest.approx(0.0, abs=1e-9)  # gripper level


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-0.95, 0.95), min_size=5, max_size=5))
def test_planar_model_matches_the_urdf_chain(fractions: list[float]) -> None:
    lo, hi = np.radians(kin.URDF_LOWER_DEG[:5]), np.radians(kin.URDF_UPPER_DEG[:5])
    q_urdf = (lo + hi) / 2 + np.array(fractions) * (hi - lo) / 2
    np.testing.assert_allclose(kin.fk(G, kin.from_urdf(q_urdf))[:3], urdf_p(q_urdf), atol=0.3)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(280, 390), st.floats(-60, 60), st.floats(30, 200), st.floats(-30, 10),
    st.floats(-60, 60),
)  # fmt: skip
def test_ik_inverts_fk(r: float, heading: float, z: float, pitch: float, roll: float) -> None:
    yaw, p, rl = math.radians(heading), math.radians(pitch), math.radians(roll)
    x, y = r * math.cos(yaw), r * math.sin(yaw)
    q, why = kin.solve(G, x, y, z, p, rl)
    if q is None:  # refused: then for a stated reason, and a joint really is out of range
        assert "outside" in why or "reach" in why
        return
    assert kin.within_limits(q)[0]
    np.testing.assert_allclose(kin.fk(G, q), [x, y, z, p, rl], atol=1e-6)


@pytest.mark.parametrize(
    ("xyz", "reason"),
    [
        (
            (200.0, 0.0, 30.0),
            "wrist flex",
        ),  # level gripper this close: the wrist cannot bend so far
        ((600.0, 0.0, 60.0), "beyond reach"),
        ((0.0, 0.0, 100.0), "pan axis"),
        ((float("nan"), 0.0, 100.0), "non-finite"),
    ],
)
def test_unreachable_targets_say_why(xyz: tuple[float, float, float], reason: str) -> None:
    q, why = kin.solve(G, *xyz, 0.0, 0.0)
    assert q is None and reason in why


def test_jaw_chord_round_trip_and_range() -> None:
    for mm in (0.0, 5.0, 20.0, 32.0, G.jaw_max_mm):
        assert kin.jaw_opening_mm(G, kin.jaw_angle_rad(G, mm)) == pytest.approx(mm, abs=1e-9)
    widest = math.radians(kin.URDF_UPPER_DEG[5])
    assert kin.jaw_angle_rad(G, G.jaw_max_mm) < widest  # the range fits the joint's limit


def test_encoders_round_trip_with_direction() -> None:
    enc = kin.Encoders((2048, 1000, 3000, 2048, 2048, 2048), (1, -1, 1, -1, 1, 1))
    q = np.radians([10.0, -20.0, 30.0, 5.0, -90.0, 40.0])
    raw = enc.to_raw(q)
    assert raw[1] == round(1000 + 20 / 360 * 4096)  # the reversed horn counts down
    np.testing.assert_allclose(enc.to_urdf(raw), q, atol=2 * math.pi / 4096)


def test_search_poses_are_all_reachable_and_in_the_workspace() -> None:
    cfg = So101Config()
    poses = search_poses(cfg.geometry, cfg.workspace)
    assert len(poses) >= 20
    for x, y, z in poses:
        assert cfg.workspace.check(x, y, z)[0]
        assert kin.solve(G, x, y, z, 0.0, 0.0)[0] is not None
