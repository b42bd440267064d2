"""Which object the heads acquire: a full scan, the smallest thing seen, both heads on one
object (checked against the simulator's truth)."""

from __future__ import annotations

import asyncio
import dataclasses
import time

import numpy as np
import pytest
from rig_support import embedded_daemon, fast_config
from target_support import nearest, seen_at

from server.control.grasp import Outcome
from server.control.loops import SIDES, GraspError, look
from server.control.target import TargetTrack, alike, compact
from server.control.vergence import Sighting, scan_done, scan_pattern, smallest
from server.pipeline.features import ObjectFeatures
from server.pipeline.segmentation import Blob


def test_the_scan_goes_a_ring_past_the_first_candidate() -> None:
    far = Sighting((0.3, 0.0), 900.0, 2)
    assert not scan_done([], 1) and not scan_done([], 6)  # nothing seen: on
    assert not scan_done([Sighting((0.0, 0.0), 5000.0, 0)], 1)  # ring 1 always
    assert scan_done([Sighting((0.0, 0.0), 5000.0, 0)], 2)
    assert not scan_done([far], 3) and scan_done([far], 4)  # one ring past the first hit


def test_the_smallest_thing_of_the_whole_scan_is_the_object() -> None:
    first = Sighting((0.0, 0.0), 5000.0, 0)  # a distractor, seen first
    seen = [first, Sighting((0.2, 0.1), 1500.0, 1), Sighting((0.25, 0.1), 6000.0, 1)]
    assert smallest(seen) is seen[1] and smallest([]) is None


def _candidate(area: float, elongation: float) -> ObjectFeatures:
    blob = Blob(area, (0.0, 0.0), 0.0, 10.0 * elongation, 10.0, (0, 0, 1, 1), 1)
    return ObjectFeatures(np.zeros(2), area, blob)


def test_a_fragment_is_no_object_and_areas_compare_between_heads() -> None:
    assert compact(_candidate(1500.0, 1.1)) and not compact(_candidate(300.0, 2.3))
    assert alike(1500.0, 2100.0) and not alike(1500.0, 4000.0)


def test_a_track_looks_further_after_a_large_head_move() -> None:
    track = TargetTrack()
    track.choose({"left": np.array([600.0, 300.0])}, auto=True)
    track.head_moved("left", (-220.0, 0.0))  # predicted at 380; the gain was off: at 300
    cands = (_candidate(1500.0, 1.1),)
    cands = (dataclasses.replace(cands[0], o=np.array([300.0, 300.0])),)
    from server.pipeline.features import ImageFeatures

    followed = track.follow("left", ImageFeatures(None, None, [], None, cands))
    assert followed.obj is cands[0] and track.slack["left"] == 0.0
    track.clear()
    assert not track.auto and not track.active


def test_an_acquired_object_not_where_expected_is_taken_up_again_by_its_size() -> None:
    from server.pipeline.features import ImageFeatures

    def at(uv: tuple[float, float], area: float) -> ObjectFeatures:
        return dataclasses.replace(_candidate(area, 1.1), o=np.array(uv))

    track = TargetTrack()
    track.choose({"left": np.array([380.0, 290.0])}, auto=True, areas={"left": 1500.0})
    # The stand moved: every object 120 px to the left; the object is the one of its size.
    shifted = (at((80.0, 300.0), 6000.0), at((262.0, 288.0), 1600.0))
    f = track.follow("left", ImageFeatures(None, None, [], None, shifted))
    assert f.obj is shifted[1] and track.uv["left"].tolist() == [262.0, 288.0]
    # Hidden by the gripper: only a distractor is left, 2.5 times its size or more.
    f = track.follow("left", ImageFeatures(None, None, [], None, (at((260.0, 300.0), 4000.0),)))
    assert f.obj is None
    # The operator's choice is looked for where it was, and nowhere else.
    track.choose({"left": np.array([380.0, 290.0])}, areas={"left": 1500.0})
    assert track.follow("left", ImageFeatures(None, None, [], None, shifted)).obj is None


@pytest.fixture
async def still():
    """The daemon with the heads left where they start (no vergence before a grasp)."""
    cfg = fast_config()
    cfg.control = dataclasses.replace(cfg.control, vergence_at_start=False)
    async with embedded_daemon(cfg) as rig:
        yield rig


def _centred(rig, index: int) -> list[bool]:
    """Whether object ``index`` is at each image's centre, by the true cameras."""
    out = []
    for side in SIDES:
        u, v = seen_at(rig, index, side)
        out.append(abs(u - 384.0) < 25 and abs(v - 288.0) < 25)
    return out


async def test_distractors_at_the_view_centre_are_not_taken_for_the_object(still) -> None:
    sup, ctl = still
    rig = sup.rig
    assert rig is not None
    # Two bright boxes larger than the object where the heads look, the object out of both
    # views: the smallest blob in view is a box, and only a scan finds the object.
    rig.place_object(250.0, -100.0, 40.0)
    rig.add_distractor(300.0, -20.0, 0.0, size_mm=28.0)
    rig.add_distractor(300.0, 35.0, 0.0, size_mm=28.0)
    raw = dataclasses.replace(ctl.vergence.rig, target=None)
    feats = await look(raw, time.monotonic(), ctl.vergence.params)
    for s in SIDES:
        assert {nearest(rig, c.o, s) for c in feats[s].candidates} == {1, 2}, s  # by truth
    assert not ctl.vergence.agreed(feats)  # more than one candidate: a scan
    acquired: list[int] = []
    acquire = ctl.vergence.acquire

    async def watched(feats, *args, **kwargs):
        out = await acquire(feats, *args, **kwargs)
        acquired.append(out[1])
        assert _centred(rig, 0) == [True, True], [seen_at(rig, 0, s) for s in SIDES]
        return out

    ctl.vergence.acquire = watched  # type: ignore[method-assign]
    record = ctl.start_grasp()
    await asyncio.wait_for(ctl.wait(record.id), 60)
    assert acquired and acquired[0] >= 8  # the first ring, all of it
    assert record.outcome == Outcome.SUCCEEDED, record.reason
    assert [o.index for o in rig.truth().objects if o.held] == [0]


def test_one_alike_candidate_in_each_view_needs_no_scan() -> None:
    from server.control.loops import RigHandles, VergenceLoop
    from server.pipeline.features import ImageFeatures

    def view(*areas: float) -> ImageFeatures:
        cands = tuple(_candidate(a, 1.1) for a in areas)
        return ImageFeatures(None, cands[0] if cands else None, [], None, cands)

    loop = VergenceLoop(RigHandles(None, {}, {}, TargetTrack()))  # type: ignore[arg-type]
    assert loop.agreed({"left": view(1500.0), "right": view(1800.0)})
    assert not loop.agreed({"left": view(1500.0), "right": view(1500.0, 6000.0)})
    assert not loop.agreed({"left": view(1500.0), "right": view(4500.0)})  # unlike
    assert not loop.agreed({"left": view(1500.0), "right": view()})


async def test_heads_on_two_objects_are_found_out(still) -> None:
    sup, ctl = still
    rig = sup.rig
    assert rig is not None
    rig.add_distractor(300.0, 60.0, 0.0, size_mm=30.0)  # object 1, beside the object
    vergence = ctl.vergence
    track = TargetTrack()
    vergence.rig.target = track
    # The left head on the object, the right one on the box.
    track.choose({"left": np.array(seen_at(rig, 0, "left")),
                  "right": np.array(seen_at(rig, 1, "right"))}, auto=True)  # fmt: skip
    feats = await vergence.settle(max_steps=8)
    assert _centred(rig, 0)[0] and not _centred(rig, 0)[1]
    assert [nearest(rig, feats[s].obj.o, s) for s in SIDES] == [0, 1]
    try:
        mended = vergence._mend(feats)
    except GraspError as e:  # or: the object is not to be seen apart in the right image
        assert e.outcome == Outcome.LOST_TARGET and "only the left head" in e.reason
        return
    # Mended: the right image's object is the left one's match, the object by truth.
    assert [nearest(rig, mended[s].obj.o, s) for s in SIDES] == [0, 0]


async def test_a_grasp_ends_with_its_own_choice_dropped(still) -> None:
    sup, ctl = still
    record = ctl.start_grasp()
    await asyncio.wait_for(ctl.wait(record.id), 60)
    assert record.outcome == Outcome.SUCCEEDED, record.reason
    assert sup.rig is not None and sup.rig.truth().objects[0].held
    assert not ctl.target.active  # the acquisition's choice is no operator's


def test_a_scan_near_a_limit_looks_up_to_the_limit() -> None:
    step = (0.3, 0.2)
    limits = {"pan": (-1.0, 1.0), "tilt": (-0.5, 0.3)}
    dropped = scan_pattern((0.0, 0.15), step, limits, rings=1)
    clamped = scan_pattern((0.0, 0.15), step, limits, rings=1, clamp=True)
    assert all(t <= 0.3 for _, t in clamped) and len(clamped) == len(dropped) + 3
    assert {(p, 0.3) for p in (-0.3, 0.0, 0.3)} <= set(clamped)  # the row at the limit
    # At the limit already: nothing is added where the head looks now.
    assert scan_pattern((0.0, 0.3), step, limits, 1, clamp=True) == scan_pattern(
        (0.0, 0.3), step, limits, 1
    )


async def test_a_trial_starts_with_the_drivers_knowing_where_the_heads_are(monkeypatch) -> None:
    """The trial's set-up turns the heads behind the drivers' backs; the grasp must start
    from where the seed put them (truth), not from the pose the drivers read at connect."""
    import server.control.loops as loops
    import server.experiments.trial as trial
    from server.experiments.scenario import load_scenario, trials

    rigs, seen = [], []
    make_rig = trial.make_rig
    monkeypatch.setattr(
        trial, "make_rig", lambda *a, **k: rigs.append(make_rig(*a, **k)) or rigs[-1]
    )
    run = loops.GraspLoop._run

    async def first_look(self, record):
        truth = rigs[-1].truth().ptu
        seen.append([np.subtract(self.rig.ptus[s].angles(), truth[s]) for s in SIDES])
        return await run(self, record)

    monkeypatch.setattr(loops.GraspLoop, "_run", first_look)
    scenario = load_scenario("scenarios/hard.toml")
    spec = trials(scenario, 1, 1)[0]
    await trial.run_trial(spec, "lsq", scenario.protocol, gain=1.0)
    assert seen and np.degrees(np.abs(seen[0])).max() < 1.0, np.degrees(seen[0])
