"""The model learner on synthetic data with a known answer (server/pipeline/learner.py)."""

from __future__ import annotations

import math

import numpy as np

from server.pipeline.learner import ModelLearner, heading


def _j_model(rng: np.random.Generator) -> np.ndarray:
    """A plausible stacked Jacobian: two cameras, about 5 px/mm, looking down at an angle."""
    j = np.zeros((4, 3))
    for cam, tilt in ((0, 0.3), (2, -0.25)):
        j[cam] = [0.2, -5.0, 0.8 * math.sin(tilt)]
        j[cam + 1] = [-5.0 * math.cos(tilt), 0.3, 2.0 * math.sin(tilt) + 0.5]
    return j + rng.normal(0, 0.2, (4, 3))


def _moves(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """Moves of 4-20 mm in random directions, as the approach makes them."""
    out = []
    for _ in range(n):
        d = rng.normal(0, 1, 3)
        out.append(d / np.linalg.norm(d) * rng.uniform(4, 20))
    return out


def _truth(j_model: np.ndarray, yaw: float, a: np.ndarray) -> np.ndarray:
    r = heading(yaw)
    return j_model @ r @ a @ r.T


def test_it_converges_to_a_known_scale_and_affine_error() -> None:
    rng = np.random.default_rng(1)
    # Stripes 20 % longer and spaced 10 % wider than told, the z column 15 % weak, a skew.
    a_true = np.array([[1 / 1.2, 0.02, 0.0], [0.0, 1 / 1.1, 0.03], [0.04, 0.0, 0.85]])
    learner = ModelLearner()
    j, yaw = _j_model(rng), 0.3
    for move in _moves(rng, 20):
        dsep = _truth(j, yaw, a_true) @ move + rng.normal(0, 0.3, 4)
        assert learner.observe(j, yaw, move, dsep)
        yaw += rng.normal(0, 0.05)  # the gripper turns a little as the arm moves
    # The scales within 1.5 % (the skews, which the prior holds more firmly, within 0.05).
    assert np.all(np.abs(np.diag(learner.a) - np.diag(a_true)) <= 0.015)
    np.testing.assert_allclose(learner.a, a_true, atol=0.05)
    assert np.all(learner.confidence > 0.8)
    # ... and the displacement it estimates is the true one, where the model's is 20 % short.
    true_disp = np.array([40.0 * math.cos(yaw), 40.0 * math.sin(yaw), -12.0])
    sep = _truth(j, yaw, a_true) @ true_disp
    learnt = learner.displacement(j, yaw, sep)
    model = np.linalg.lstsq(j, sep, rcond=None)[0]
    assert np.linalg.norm(learnt - true_disp) < 1.0
    assert np.linalg.norm(model - true_disp) > 5.0


def test_with_little_data_it_leans_on_the_model() -> None:
    rng = np.random.default_rng(2)
    learner = ModelLearner()
    j = _j_model(rng)
    move = np.array([4.0, 0.0, 0.0])
    assert learner.observe(j, 0.0, move, _truth(j, 0.0, np.diag([0.8, 1, 1])) @ move)
    # One short move along the axis: a pull toward the data, not the whole way, and the
    # columns it did not excite stay at the model.
    assert 0.81 < learner.a[0, 0] < 0.95
    np.testing.assert_allclose(learner.a[:, 1:], np.eye(3)[:, 1:], atol=1e-6)
    assert learner.confidence[0] > learner.confidence[1] == learner.confidence[2] == 0.0


def test_a_mismatched_frame_is_rejected_as_an_outlier() -> None:
    rng = np.random.default_rng(3)
    a_true = np.diag([0.9, 1.0, 1.1])
    learner = ModelLearner()
    j = _j_model(rng)
    for move in _moves(rng, 8):
        learner.observe(j, 0.0, move, _truth(j, 0.0, a_true) @ move + rng.normal(0, 0.3, 4))
    before = learner.a.copy()
    move = np.array([10.0, 0.0, 0.0])
    wrong = _truth(j, 0.0, a_true) @ move + np.array([40.0, -35.0, 30.0, 25.0])  # another frame
    assert not learner.observe(j, 0.0, move, wrong)
    assert learner.rejected == 1
    np.testing.assert_array_equal(learner.a, before)


def test_consistent_data_does_not_drift() -> None:
    rng = np.random.default_rng(4)
    learner = ModelLearner()
    j = _j_model(rng)
    for move in _moves(rng, 300):
        yaw = rng.uniform(-0.5, 0.5)
        learner.observe(j, yaw, move, _truth(j, yaw, np.eye(3)) @ move + rng.normal(0, 0.5, 4))
    np.testing.assert_allclose(learner.a, np.eye(3), atol=0.02)
    assert learner.rejected < 10  # the noise is not taken for outliers


def test_a_changed_rig_is_followed() -> None:
    rng = np.random.default_rng(5)
    learner = ModelLearner()
    j = _j_model(rng)
    for move in _moves(rng, 10):
        learner.observe(j, 0.0, move, _truth(j, 0.0, np.eye(3)) @ move)
    # A head bumped: pan and tilt no longer say where it looks, so the model's z column
    # (made from them) is wrong in size and direction; the stripes still give x and y.
    bumped = np.array([[1.0, 0.0, 0.15], [0.0, 1.0, -0.1], [0.0, 0.0, 1.25]])
    for move in _moves(rng, 40):
        learner.observe(j, 0.0, move, _truth(j, 0.0, bumped) @ move + rng.normal(0, 0.3, 4))
    # Most of the way there (the older moves still weigh a little, and the prior).
    assert np.all(np.abs(learner.a - bumped) <= 0.3 * np.abs(np.eye(3) - bumped) + 0.01)


def test_a_sudden_change_beyond_the_model_resets_the_learner() -> None:
    rng = np.random.default_rng(7)
    learner = ModelLearner()
    j = _j_model(rng)
    for move in _moves(rng, 10):
        learner.observe(j, 0.0, move, _truth(j, 0.0, np.eye(3)) @ move)
    # The images now move at right angles to what the model says: not a correction of it.
    turned = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    for move in _moves(rng, 3):
        learner.observe(j, 0.0, move, _truth(j, 0.0, turned) @ move)
    assert learner.resets == 1 and learner.accepted == 0
    np.testing.assert_array_equal(learner.a, np.eye(3))


def test_a_warm_start_keeps_what_was_learnt() -> None:
    rng = np.random.default_rng(6)
    learner = ModelLearner()
    j = _j_model(rng)
    a_true = np.diag([1 / 1.2, 1.0, 1.0])
    for move in _moves(rng, 10):
        learner.observe(j, 0.0, move, _truth(j, 0.0, a_true) @ move)
    learner.carry_over()
    learnt = learner.a[0, 0]
    assert abs(learnt - 1 / 1.2) < 0.2 * (1 - 1 / 1.2)  # most of the way from the model
    # The next grasp's first move, consistent with it, keeps it.
    move = np.array([8.0, 2.0, -3.0])
    learner.observe(j, 0.2, move, _truth(j, 0.2, a_true) @ move)
    assert abs(learner.a[0, 0] - 1 / 1.2) <= abs(learnt - 1 / 1.2) + 1e-9


def test_a_correction_inside_the_deadband_is_not_used() -> None:
    """The weak-perspective model misses a long move's perspective by a percent or two even
    when it is right: fitting that in would move the reference point by D_x times as much,
    so the estimate keeps the model's column until the moves take it clear of the band."""
    rng = np.random.default_rng(8)
    j = _j_model(rng)
    near = np.diag([1.015, 1.0, 1.0])  # the size of the perspective's miss along the axis
    learner = ModelLearner()
    for move in _moves(rng, 12):
        learner.observe(j, 0.0, move, _truth(j, 0.0, near) @ move)
    assert abs(learner.a[0, 0] - 1.015) < 0.01  # learnt...
    np.testing.assert_array_equal(learner.used, np.eye(3))  # ...and not used
    sep = _truth(j, 0.0, near) @ np.array([40.0, 0.0, 0.0])
    model = np.linalg.lstsq(j, sep, rcond=None)[0]
    np.testing.assert_allclose(learner.displacement(j, 0.0, sep), model)
    # A stripe length error is clear of it: used in full, no shrinking toward the model.
    learner = ModelLearner()
    wrong = np.diag([1 / 1.2, 1.0, 1.0])
    for move in _moves(rng, 12):
        learner.observe(j, 0.0, move, _truth(j, 0.0, wrong) @ move)
    assert abs(learner.a[0, 0] - 1 / 1.2) < 0.01
    np.testing.assert_array_equal(learner.used[:, 0], learner.a[:, 0])


def test_what_a_change_taught_falsely_is_dropped_when_the_model_explains_better() -> None:
    """A move straddling a change of the rig (the stand moved mid-grasp: the next look's
    J_model is measured afresh and right again) teaches a false correction; the next move,
    which the model explains better than what was learnt, drops it."""
    rng = np.random.default_rng(9)
    j = _j_model(rng)
    learner = ModelLearner()
    straddle = np.array([[1.25, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    for move in _moves(rng, 3):
        assert learner.observe(j, 0.0, move, _truth(j, 0.0, straddle) @ move)
    assert learner.used[0, 0] > 1.1  # most of the way to the false 1.25
    move = np.array([12.0, 0.0, -6.0])
    assert learner.observe(j, 0.0, move, _truth(j, 0.0, np.eye(3)) @ move)
    assert learner.resets == 1
    np.testing.assert_allclose(learner.used, np.eye(3), atol=1e-9)
