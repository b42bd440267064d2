"""A move the scene moved under teaches a learning estimate nothing (``scene_moved``).

The heads stand still over each move of the arm, so O should not move in the images; when
the cameras move under a move (the stand pushed, its height changed) or the object does,
the loop tells the estimate, which then does not pair the looks across it. Judged by the
simulator's truth: the disturbance that struck, and the true final error.
"""

from __future__ import annotations

import asyncio

import pytest

from server.experiments.scenario import Scenario, trials
from server.experiments.trial import run_trial
from server.pipeline.estimator import DisplacementEstimator


def _run(monkeypatch: pytest.MonkeyPatch, disturbance: str | None, n: int) -> list[tuple]:
    calls: list[int] = []
    scene_moved = DisplacementEstimator.scene_moved

    def spy(self: DisplacementEstimator) -> None:
        calls.append(1)
        scene_moved(self)

    monkeypatch.setattr(DisplacementEstimator, "scene_moved", spy)
    sc = Scenario()
    out = []
    for spec in trials(sc, n, 11)[::n]:  # one trial per δ range
        calls.clear()
        r = asyncio.run(run_trial(spec, "adaptive", sc.protocol, disturbance, gain=1.0))
        out.append((r, len(calls)))
    return out


def test_an_undisturbed_grasp_never_calls_the_scene_moved(monkeypatch) -> None:
    for r, calls in _run(monkeypatch, None, 1):
        assert r.success, r
        assert calls == 0, r  # O stood still in both images over every move


@pytest.mark.parametrize("kind", ["stand_height", "baseline", "object_moved"])
def test_a_move_the_scene_moved_under_is_not_learnt_from(monkeypatch, kind: str) -> None:
    for r, calls in _run(monkeypatch, kind, 1):
        assert r.disturbed_at == 1, r  # the truth: it struck as the first move went out
        assert calls == 1, r  # found out once, at that move
        assert r.success, r
        # Without the check, on these same trials: 2.6 and 1.6 mm after the stand's height
        # changed, 9.2 mm and a failed grasp after the object moved (what the move taught).
        assert r.error_mm is not None and r.error_mm < 1.5, r
