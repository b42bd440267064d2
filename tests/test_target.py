"""The operator's choice among several objects: picked by a click, matched in the other
image, kept frame to frame, and grasped (checked against the simulator's truth)."""

from __future__ import annotations

import asyncio

import api_support
import cv2
import numpy as np
import pytest
from api_support import TRANSPORTS, Caller
from conftest import until
from target_support import held, nearest, seen_at, three_objects, verged

from server.control.target import NoCandidate, TargetTrack, match, pick
from server.pipeline.features import ImageFeatures, ObjectFeatures

api_fixture = api_support.api_fixture
make_client_fixture = api_support.make_client_fixture
rig_fixture = api_support.rig_fixture

CENTRE = (384.0, 288.0)
GAIN = (1500.0, 1500.0)


def feats(*uvs: tuple[float, float]) -> ImageFeatures:
    cands = tuple(ObjectFeatures(np.array(uv, float), 400.0, None, 20.0) for uv in uvs)  # type: ignore[arg-type]
    return ImageFeatures(None, cands[0] if cands else None, [], None, cands)


def test_a_click_picks_the_candidate_under_it_and_nothing_far_from_every_one() -> None:
    f = feats((100.0, 300.0), (250.0, 300.0))
    assert pick(f, (245.0, 310.0)).o.tolist() == [250.0, 300.0]
    with pytest.raises(NoCandidate, match=r"no object within 40 px of \(500, 100\)"):
        pick(f, (500.0, 100.0))
    with pytest.raises(NoCandidate, match="no candidate is seen"):
        pick(feats(), (1.0, 1.0))


def test_the_match_follows_the_layout_even_when_each_head_fixates_another_object() -> None:
    # Left fixates the rightmost of three, right the leftmost: the layouts agree only
    # shifted (rows sloped differently, as a row along the baseline is seen from each side).
    left = feats((76.0, 311.0), (235.0, 300.0), (384.0, 290.0))
    right = feats((385.0, 290.0), (529.0, 305.0), (683.0, 322.0))
    for k in range(3):
        chosen = left.candidates[k]
        found = match(chosen, left, right, (CENTRE, CENTRE), (GAIN, GAIN))
        assert found is right.candidates[k], k
    with pytest.raises(NoCandidate):
        match(left.candidates[0], left, feats(), (CENTRE, CENTRE), (GAIN, GAIN))


def test_the_track_follows_its_object_not_the_default_rule() -> None:
    track = TargetTrack()
    f = feats((200.0, 300.0), (380.0, 290.0))  # the default rule takes the first
    assert track.follow("left", f) is f  # nothing chosen: unchanged
    track.choose({"left": np.array([380.0, 290.0])})
    assert track.follow("left", f).obj.o.tolist() == [380.0, 290.0]
    # The head turned by what would move the object 100 px left; the object moved so.
    track.head_moved("left", (-100.0, 0.0))
    moved = feats((96.0, 302.0), (283.0, 291.0))
    assert track.follow("left", moved).obj.o.tolist() == [283.0, 291.0]
    gone = track.follow("left", feats((100.0, 100.0)))  # not near where expected: not seen
    assert gone.obj is None and track.as_dict()["left"] == [283.0, 291.0]


@pytest.fixture(params=TRANSPORTS)
async def call(request, api):
    caller = Caller(api, request.param)
    yield caller
    await caller.close()


async def grasped(call, rig) -> list[int]:
    status, started = await call("grasp.start")
    assert status == call.ok("grasp.start"), started
    async with asyncio.timeout(60):
        while True:
            _, record = await call("grasp.get", {"id": started["id"]})
            if record["state"] == "done":
                break
            await asyncio.sleep(0.05)
    assert record["outcome"] == "succeeded", record
    return held(rig[0].rig)


@pytest.mark.parametrize("index", [1, 2])
async def test_the_clicked_object_is_the_one_grasped(call, rig, index: int) -> None:
    sup, ctl = rig
    three_objects(sup.rig)
    await verged(ctl)
    u, v = seen_at(sup.rig, index, "left")
    status, body = await call("target.choose", {"camera": "left", "u": u, "v": v})
    assert status == 200, body
    # The chosen blob, and its match in the right image, are that object by the truth.
    assert [nearest(sup.rig, body["target"][s], s) for s in ("left", "right")] == [index] * 2
    status, body = await call("target.get")
    assert status == 200 and body["target"]["left"] is not None
    assert await grasped(call, rig) == [index]
    status, body = await call("target.get")  # grasped: the choice is spent
    assert body["target"] == {"left": None, "right": None}


async def test_a_click_beside_every_object_is_refused_and_changes_nothing(call, rig) -> None:
    sup, ctl = rig
    three_objects(sup.rig)
    await verged(ctl)
    status, body = await call("target.choose", {"camera": "right", "u": 700.0, "v": 40.0})
    assert status == 404 and body["error"]["code"] == "no_object_here", body
    assert "right image: no object within 40 px" in body["error"]["message"]
    assert not ctl.target.active
    for bad in ({"camera": "middle", "u": 1.0, "v": 1.0}, {"camera": "left", "u": 900.0, "v": 1.0},
                {"camera": "left", "u": 10.0}):  # fmt: skip
        status, body = await call("target.choose", bad)
        assert status == 422, (bad, body)
    status, body = await call("target.choose", {"camera": "left", "u": 1.0, "v": 1.0}, auth=False)
    assert status == 401
    assert not ctl.target.active


async def test_no_choice_while_a_grasp_runs(call, rig) -> None:
    sup, ctl = rig
    u, v = seen_at(sup.rig, 0, "left")
    status, _ = await call("grasp.start")
    status, body = await call("target.choose", {"camera": "left", "u": u, "v": v})
    assert status == 409 and body["error"]["code"] == "grasp_running", body
    await ctl.wait()


def magenta_near(jpeg: bytes, uv: list[float], radius: float = 45.0) -> int:
    """Pixels of the overlay's chosen-object colour within ``radius`` of ``uv``."""
    img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR).astype(int)
    b, g, r = img[..., 0], img[..., 1], img[..., 2]
    mask = (b > 180) & (r > 180) & (g < 130)
    vv, uu = np.nonzero(mask)
    return int(np.sum(np.hypot(uu - uv[0], vv - uv[1]) < radius))


async def test_the_chosen_object_is_ringed_in_both_views(api, rig) -> None:
    sup, ctl = rig
    three_objects(sup.rig)
    await verged(ctl)
    caller = Caller(api, "rest")
    u, v = seen_at(sup.rig, 2, "left")
    status, body = await caller("target.choose", {"camera": "left", "u": u, "v": v})
    assert status == 200, body
    ctl.vergence.enabled = False  # the views hold still while they are looked at
    for side in ("left", "right"):
        resp = await api.get(f"/api/v1/cameras/{side}/snapshot?overlay=1")
        assert resp.status == 200
        jpeg = await resp.read()
        uv = ctl.target.as_dict()[side]
        assert uv is not None and magenta_near(jpeg, uv) > 50, side
        for other in (0, 1):  # the others are not ringed
            assert magenta_near(jpeg, seen_at(sup.rig, other, side), 30.0) == 0, (side, other)
        plain = await (await api.get(f"/api/v1/cameras/{side}/snapshot")).read()
        assert magenta_near(plain, uv) == 0


async def test_the_3d_view_marks_the_chosen_object(rig) -> None:
    from server.viz import VizService

    sup, ctl = rig
    three_objects(sup.rig)
    await verged(ctl)
    viz = VizService(sup, ctl, "127.0.0.1", 0)
    await viz.start()
    try:
        await until(lambda: "/truth/object" in viz.nodes, 10, "the truth layer")
        assert "/truth/chosen" not in viz.nodes  # nothing chosen yet
        await ctl.choose_target("left", seen_at(sup.rig, 1, "left"))
        await until(lambda: "/truth/chosen" in viz.nodes, 10, "the chosen object marked")
        where = np.array(viz.nodes["/truth/chosen"].position_m)  # type: ignore[attr-defined]
        true = np.array(sup.rig.truth().objects[1].centroid_mm) / 1000
        assert np.allclose(where, true, atol=0.002)
        ctl.clear_target()
        await until(lambda: "/truth/chosen" not in viz.nodes, 10, "the mark gone")
    finally:
        await viz.close()
