"""The three estimates on the simulated rig's full-perspective cameras, across the δ ranges.

Each trial verges both cameras on the object, then walks the gripper toward the reference
point by eq 8; at every state all three methods estimate the same displacement from the
same rendered frames. The adaptive method learns from the moves it has seen.
"""

from __future__ import annotations

import math
import zlib

import numpy as np
import pytest

from server.control.grasp import GraspParams, approach_step, cycling_at_best, excitation_step
from server.pipeline.estimator import DisplacementEstimator, StereoObservation
from server.pipeline.features import extract
from server.sim.camera_model import Intrinsics
from server.sim.head import HeadParams, Mounting, StandPlacement, aim_angles, camera
from server.sim.render import ImagingParams, Renderer
from server.sim.scene import GripperGeometry, SceneObject, body_solid, gripper_solids, post_solid

AXES = (100.0, 100.0, 300.0)
RANGES = {"0-5": (0.0, 5.0), "13-17": (13.0, 17.0), "23-27": (23.0, 27.0)}


def _random_head(rng: np.random.Generator, obj: np.ndarray, delta_deg: float) -> HeadParams:
    height = 400.0 + AXES[2] - obj[2]
    stand_x = obj[0] + height * math.tan(math.radians(delta_deg))

    def intr() -> Intrinsics:
        return Intrinsics(
            fx=rng.uniform(1350, 1650), aspect=rng.uniform(0.98, 1.02),
            cx=384 + rng.uniform(-12, 12), cy=288 + rng.uniform(-12, 12),
            k1=rng.uniform(-0.25, 0.0), k2=rng.uniform(0.0, 0.05),
        )  # fmt: skip

    def mount() -> Mounting:
        off = (rng.uniform(-8, 8), rng.uniform(-8, 8), rng.uniform(-60, -30))
        return Mounting(off, rng.uniform(-0.02, 0.02))

    stand = StandPlacement(
        x_mm=stand_x, y_mm=rng.uniform(-20, 20), yaw_rad=rng.uniform(-0.04, 0.04)
    )
    return HeadParams(stand, mount(), mount(), intr(), intr())


def _trial(rng: np.random.Generator, delta_deg: float, steps: int = 5) -> dict[str, list[float]]:
    obj = SceneObject(
        position=np.array([rng.uniform(250, 330), rng.uniform(-60, 60), rng.uniform(25, 80)])
    )
    head = _random_head(rng, obj.position, delta_deg)
    o = obj.position + np.array([0.0, 0.0, obj.height / 2])
    u = o[:2] / np.linalg.norm(o[:2])
    p = (
        o
        + np.array([*(-u * rng.uniform(50, 80)), 0.0])
        + np.array([0, rng.uniform(-25, 25), rng.uniform(0, 35)])
    )
    angles = {s: aim_angles(head, s, o + rng.normal(0, 1.0, 3), AXES) for s in ("left", "right")}
    renderers = {
        s: Renderer(768, 576, ImagingParams(), seed=int(rng.integers(1 << 30))) for s in angles
    }
    ests = {m: DisplacementEstimator(m) for m in ("paper", "lsq", "adaptive")}
    errors: dict[str, list[float]] = {m: [] for m in ests}
    params = GraspParams()
    for k in range(steps):
        yaw = math.atan2(p[1], p[0])
        solids = [*post_solid(obj), body_solid(obj, obj.position, True)]
        solids += gripper_solids(p, yaw, 0.0, 0.0, 32.0, GripperGeometry())
        feats = {}
        for s, (pan, tilt) in angles.items():
            img, _ = renderers[s].render(camera(head, s, pan, tilt, AXES), solids)
            feats[s] = extract(img)
        obs = StereoObservation(
            feats["left"], feats["right"], angles["left"], angles["right"], yaw, 32.0
        )
        assert obs.complete(), f"step {k}: not all features seen: {feats}"
        truth = o - p
        deltas = {m: e.estimate(obs, p).displacement for m, e in ests.items()}
        if k >= 2:  # after the adaptive method has seen two moves
            for m, d in deltas.items():
                errors[m].append(float(np.linalg.norm(d - truth)))
        p = p + approach_step(deltas["adaptive"], p, params).command
    return errors


@pytest.mark.parametrize("name", list(RANGES))
def test_estimate_errors_by_delta_range(name: str, capsys) -> None:
    lo, hi = RANGES[name]
    rng = np.random.default_rng(zlib.crc32(name.encode()))  # str hash() is salted per run
    totals: dict[str, list[float]] = {"paper": [], "lsq": [], "adaptive": []}
    for _ in range(8):
        for m, e in _trial(rng, rng.uniform(lo, hi)).items():
            totals[m] += e
    means = {m: float(np.mean(v)) for m, v in totals.items()}
    with capsys.disabled():
        print(
            f"\nδ {name}°: |estimated − true displacement| mean "
            + ", ".join(f"{m} {v:.2f} mm" for m, v in means.items())
            + f" (n = {len(totals['paper'])} states)"
        )
    assert means["adaptive"] < means["paper"]
    assert means["lsq"] < means["paper"]


def test_the_approach_stops_where_it_cycles_at_its_best_pose() -> None:
    """Back at a pose it has been at (the arm's resolution sends it between two), the loop
    grasps from the better of the cycle's poses; a new pose, or a worse one, goes on."""
    a, b = np.array([250.0, 0.0, 60.0]), np.array([251.4, 0.3, 60.0])
    visits = [(np.array([200.0, 0.0, 90.0]), 9.0), (a, 1.4), (b, 1.1)]
    assert not cycling_at_best(visits, np.array([253.0, 0.0, 60.0]), 1.2, 0.5)  # a new pose
    assert cycling_at_best(visits, a + 0.2, 1.3, 0.5)  # back at a: within 0.5 of b's 1.1
    assert not cycling_at_best(visits, a, 1.8, 0.5)  # back, but b was better: go there
    # The arm did not move at all (a target below the floor): its best is where it stands.
    assert cycling_at_best([(a, 15.84)], a, 15.86, 0.5)
    # The earlier, better pose it left before the cycle began does not count.
    assert cycling_at_best([(b, 0.2), (a, 3.0)], a, 3.1, 0.5)


def test_over_the_object_the_approach_descends_only_to_where_the_jaws_clear_it() -> None:
    """A gripper that starts above the object (its point 26 mm away horizontally, 35 mm
    below) moves back toward the reference point but keeps its jaws' bottom (18 mm below P)
    10 mm over O; from outside the zone the same error descends freely."""
    p = GraspParams(gains=(0.9, 0.9, 0.9))
    arm = np.array([230.0, 0.0, 110.0])
    over = approach_step(np.array([15.0, 20.0, -35.0]), arm, p).command
    assert over[2] == pytest.approx(-35.0 + 18.0 + 10.0)
    assert np.linalg.norm(over[:2]) > 20  # it still moves away, toward the reference point
    clear = approach_step(np.array([60.0, 0.0, -35.0]), arm, p).command
    assert clear[2] == pytest.approx(0.9 * -35.0)
    # Already low beside it (jaws level with the object): the rule never lifts the gripper.
    beside = approach_step(np.array([30.0, 0.0, 2.0]), arm, p).command
    assert beside[2] == pytest.approx(0.9 * 2.0)


def test_a_jaw_that_would_sweep_down_through_the_object_beside_p_keeps_clear() -> None:
    """O 18 mm ahead of P and 29 mm to its side, 35 mm below: outside a disc round P, but
    under a jaw (which reaches 20 mm to the side), and the move toward the reference point
    sweeps that jaw down through it (a toppled cylinder in Table 1's trial 87 at 23-27°, by
    the physics). The footprint along the move keeps the descent above it; an object as far
    to the side but further ahead than the jaws reach all along the move is no reason to
    hold back."""
    p = GraspParams(gains=(1.0, 1.0, 1.0))
    arm = np.array([225.6, -17.4, 108.4])
    u = np.array([arm[0], arm[1]]) / np.hypot(arm[0], arm[1])
    side = np.array([u[1], -u[0]])  # to the gripper's right
    o = 18.0 * u + 29.0 * side
    cmd = approach_step(np.array([o[0], o[1], -35.0]), arm, p).command
    assert cmd[2] >= -35.0 + 18.0 + 10.0 - 1e-9
    far = 75.0 * u + 29.0 * side  # the move ends at D_x = 40 before it: never under a jaw
    free = approach_step(np.array([far[0], far[1], -35.0]), arm, p).command
    assert free[2] == pytest.approx(-35.0)


def test_adaptive_learns_stripes_longer_than_told() -> None:
    """Stripes 20 % longer than G_l says: lsq's Δ is 20 % short along the gripper's axis, at
    the reference point D_x · 0.2 = 8 mm; adaptive, given the one move along the axis it asks
    for, learns the axis' scale and ends within a few per cent of it."""
    rng = np.random.default_rng(18)
    longer = GripperGeometry(stripe_length_mm=32.0 * 1.2)
    params = GraspParams()
    final: dict[str, list[float]] = {"lsq": [], "adaptive": []}
    asked = 0
    for _ in range(4):
        obj = SceneObject(position=np.array([rng.uniform(260, 320), rng.uniform(-40, 40), 50.0]))
        head = _random_head(rng, obj.position, rng.uniform(13, 17))
        o = obj.position + np.array([0.0, 0.0, obj.height / 2])
        u = o[:2] / np.linalg.norm(o[:2])
        p = o + np.array([*(-u * rng.uniform(65, 80)), 0.0]) + np.array([0, 10.0, 20.0])
        angles = {s: aim_angles(head, s, o, AXES) for s in ("left", "right")}
        renderers = {s: Renderer(768, 576, ImagingParams(), seed=int(rng.integers(1 << 30)))
                     for s in angles}  # fmt: skip
        ests = {m: DisplacementEstimator(m) for m in final}
        for _step in range(6):
            yaw = math.atan2(p[1], p[0])
            solids = [*post_solid(obj), body_solid(obj, obj.position, True)]
            solids += gripper_solids(p, yaw, 0.0, 0.0, 32.0, longer)
            feats = {}
            for s, (pan, tilt) in angles.items():
                img, _ = renderers[s].render(camera(head, s, pan, tilt, AXES), solids)
                feats[s] = extract(img)
            obs = StereoObservation(
                feats["left"], feats["right"], angles["left"], angles["right"], yaw, 32.0
            )
            assert obs.complete()
            est = {m: e.estimate(obs, p) for m, e in ests.items()}
            step = approach_step(est["adaptive"].displacement, p, params)
            command = step.command
            if est["adaptive"].excite is not None:
                asked += 1
                command = excitation_step(command, est["adaptive"].excite)
            p = p + command
        axis = np.array([*u, 0.0])
        for m, e in est.items():  # the axis part of Δ at the last look, against the truth
            final[m].append(abs(float((e.displacement - (o - p + command)) @ axis)))
    assert asked >= 4  # at least once per approach
    assert np.mean(final["lsq"]) > 5.0
    assert np.mean(final["adaptive"]) < 0.3 * np.mean(final["lsq"])
