"""The Broyden baseline's exploratory moves, and the loop's answer to one that hides the
object or the gripper: the same move the other way (judged by the trial's truth)."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from server.experiments.scenario import Scenario, trials
from server.experiments.trial import run_trial
from server.pipeline.broyden import BroydenEstimator
from server.pipeline.estimator import StereoObservation
from server.pipeline.features import GripperFeatures, ImageFeatures, ObjectFeatures

J_TRUE = np.array([[2.0, 0.3, -0.5], [0.1, -1.8, 0.4], [-1.9, 0.2, 0.6], [0.2, 1.7, 0.5]])
"""A made-up linear image Jacobian: (left u, v, right u, v) per mm of arm motion."""
O_IMG = np.array([400.0, 300.0, 380.0, 290.0])


def _obs(arm: np.ndarray) -> StereoObservation:
    pts = O_IMG - J_TRUE @ (np.array([300.0, 0.0, 60.0]) - arm)

    def side(i: int) -> ImageFeatures:
        g = GripperFeatures(pts[2 * i : 2 * i + 2], 100.0, 40.0, np.array([0.0, -1.0]),
                            np.array([-1.0, 0.0]), ())  # type: ignore[arg-type]  # fmt: skip
        o = ObjectFeatures(O_IMG[2 * i : 2 * i + 2], 400.0, None)  # type: ignore[arg-type]
        return ImageFeatures(g, o, [], None, (o,))

    return StereoObservation(side(0), side(1), (0.0, 0.0), (0.0, 0.0), 0.0, 30.0)


def test_the_probes_along_each_axis_recover_the_jacobian_whichever_way_they_went() -> None:
    est, arm = BroydenEstimator(), np.array([250.0, 0.0, 80.0])
    probes = []
    for k in range(3):
        e = est.estimate(_obs(arm), arm)
        assert e.probe is not None
        probes.append(e.probe)
        arm = arm + (-e.probe if k == 0 else e.probe)  # the first one reversed by the loop
    assert [p.tolist() for p in probes] == [[10, 0, 0], [0, 10, 0], [0, 0, 10]]
    e = est.estimate(_obs(arm), arm)
    assert e.probe is None and e.jacobian is not None
    np.testing.assert_allclose(e.jacobian, J_TRUE, atol=1e-9)
    np.testing.assert_allclose(e.displacement, np.array([300.0, 0.0, 60.0]) - arm, atol=1e-9)


@pytest.mark.parametrize("seed", [1000003, 1010018, 1020104])
def test_table_1_trials_a_probe_lost_are_grasped(seed: int) -> None:
    """One per δ range of the nine Table 1 trials whose first or second probe hid the
    object in an image (they ended ``lost_target`` there before the loop reversed it)."""
    sc = Scenario()
    spec = next(s for s in trials(sc, 100, 1) if s.seed == seed)
    r = asyncio.run(run_trial(spec, "broyden", sc.protocol, None, gain=1.0))
    assert r.success, r  # the object held after the lift, by the physics
