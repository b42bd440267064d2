"""Motion safety when requests overlap (issue: nothing moves after an e-stop or a fault, no
limit is outrun, one owner of motion at a time).

Each test drives the embedded rig through the daemon's REST API with requests in flight at
once, and judges what reached the simulated units (``overlap_support.Audit``) and what the
units did (the simulator's truth), not what the daemon says it did.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import random
import time
from collections.abc import AsyncIterator
from typing import Any

import aiohttp
import numpy as np
import pytest
from conftest import until
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from overlap_support import Audit
from reliability_support import (
    BackgroundDaemon,
    daemon,
    ready,
    record,
    rig_config,
    serve_api,
)

from server.daemon.control import ControlService
from server.daemon.supervisor import Supervisor

TOKEN = "overlap-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
HOME_MM = (250.0, 0.0, 200.0)

pytestmark = [pytest.mark.slow, pytest.mark.timeout(300)]  # slow: `make test-fast` leaves it out


class Api:
    """The daemon's REST API on 127.0.0.1, called from the daemon's own event loop."""

    def __init__(self, session: aiohttp.ClientSession, base: str) -> None:
        self.session, self.base = session, base

    async def post(self, path: str, body: dict[str, Any] | None = None) -> tuple[int, Any]:
        async with self.session.post(
            f"{self.base}/api/v1/{path}", json=body or {}, headers=AUTH
        ) as r:
            return r.status, await r.json()

    async def get(self, path: str) -> Any:
        async with self.session.get(f"{self.base}/api/v1/{path}", headers=AUTH) as r:
            return await r.json()


@contextlib.asynccontextmanager
async def rig_api(
    time_scale: float, *, vergence: bool = False, timeout_s: float = 1.0
) -> AsyncIterator[tuple[Supervisor, ControlService, Api, Audit]]:
    cfg = rig_config(time_scale, timeout_s=timeout_s)
    async with daemon(cfg, vergence=vergence) as (sup, ctl):
        runner, base = await serve_api(sup, ctl, TOKEN)
        audit = Audit(sup)
        try:
            async with aiohttp.ClientSession() as session:
                yield sup, ctl, Api(session, base), audit
        finally:
            audit.close()
            await runner.cleanup()


def gripper_mm(sup: Supervisor) -> np.ndarray:
    assert sup.rig is not None
    return np.array(sup.rig.arm.gripper_pose().position, float)


def stand_mm(sup: Supervisor) -> np.ndarray:
    assert sup.rig is not None
    return np.array(sup.rig.stand.axes_mm(), float)


async def reset_and_wait(api: Api, sup: Supervisor) -> None:
    status, _ = await api.post("reset")
    assert status == 200
    await ready(sup)


def clean(audit: Audit) -> None:
    assert audit.motion_while_barred() == []
    assert audit.violations == []


def report(attack: str, **figures: Any) -> None:
    """A row of docs/reliability.md's overlap table (written before the test's asserts, so
    that a run on older code records what it did too)."""
    record("overlap", {"attack": attack, **figures})


def motion_after(audit: Audit, device: str, t: float) -> int:
    return len(audit.tx.motion_since(t).get(device, []))


# -- 1. moves accepted before an e-stop -----------------------------------------------------------


async def test_arm_moves_given_before_a_stop_are_never_sent_after_it() -> None:
    async with rig_api(1.0) as (sup, _, api, audit):
        first = asyncio.create_task(api.post("arm/move_to", {"x_mm": 250, "y_mm": 0, "z_mm": 150}))
        await asyncio.sleep(0.05)
        second = asyncio.create_task(api.post("arm/move_to", {"x_mm": 250, "y_mm": 0, "z_mm": 300}))
        await asyncio.sleep(0.3)
        t_stop = time.monotonic()
        assert (await api.post("stop", {"reason": "test"}))[0] == 200
        (s1, r1), (s2, r2) = await first, await second
        await asyncio.sleep(0.2)
        stopped = gripper_mm(sup)
        await asyncio.sleep(1.5)
        report("arm: move_to z 150, z 300 50 ms later, stop 0.3 s later",
               motion_sent_after_stop=motion_after(audit, "arm", t_stop),
               moved_after_stop_mm=float(np.linalg.norm(gripper_mm(sup) - stopped)),
               final_z_mm=round(float(gripper_mm(sup)[2]), 1), second_status=s2)  # fmt: skip
        # The first was cut short and says where it stopped; the second never went out.
        assert s1 == 200 and r1["interrupted"] and r1["reached"]["z_mm"] > 150.5, r1
        assert s2 == 503, r2
        np.testing.assert_allclose(gripper_mm(sup), stopped, atol=0.01)
        assert stopped[2] < 200.5  # it did not rise toward the queued 300
        clean(audit)


async def test_ten_queued_arm_moves_all_drop_at_the_stop_and_stay_dropped_after_reset() -> None:
    async with rig_api(1.0) as (sup, _, api, audit):
        moves = [
            asyncio.create_task(
                api.post("arm/move_to", {"x_mm": 250, "y_mm": 0, "z_mm": 150 if i % 2 else 250})
            )
            for i in range(10)
        ]
        await asyncio.sleep(0.3)
        t_stop = time.monotonic()
        await api.post("stop", {"reason": "test"})
        done = asyncio.gather(*moves)
        await asyncio.sleep(0.2)
        stopped = gripper_mm(sup)
        await reset_and_wait(api, sup)
        t_reset = time.monotonic()
        await asyncio.sleep(1.5)
        statuses = [s for s, _ in await done]
        report("arm: 10 alternating move_to queued, stop 0.3 s later, reset",
               motion_sent_after_stop=motion_after(audit, "arm", t_stop),
               motion_sent_after_reset=motion_after(audit, "arm", t_reset),
               moved_after_stop_mm=float(np.linalg.norm(gripper_mm(sup) - stopped)),
               refused=statuses.count(503))  # fmt: skip
        assert statuses.count(503) >= 8, statuses  # at most the one in flight ran
        # Nothing queued before the stop went out after the reset either.
        assert audit.tx.motion_since(t_reset).get("arm") is None
        np.testing.assert_allclose(gripper_mm(sup), stopped, atol=0.01)
        clean(audit)


async def test_concurrent_stand_moves_stop_at_the_stop() -> None:
    async with rig_api(1.0) as (sup, _, api, audit):
        moves = [
            asyncio.create_task(api.post("stand/move_to", {"left_mm": 100 if i % 2 == 0 else 0}))
            for i in range(8)
        ]
        await asyncio.sleep(0.83)
        t_stop = time.monotonic()
        await api.post("stop", {"reason": "test"})
        done = asyncio.gather(*moves)
        await asyncio.sleep(0.2)
        stopped = stand_mm(sup)
        await asyncio.sleep(1.5)
        await done
        report("stand: 8 concurrent move_to left 100 / 0, stop at 0.83 s",
               motion_sent_after_stop=motion_after(audit, "stand", t_stop),
               moved_after_stop_mm=float(np.abs(stand_mm(sup) - stopped).max()))  # fmt: skip
        np.testing.assert_allclose(stand_mm(sup), stopped, atol=0.001)
        clean(audit)


# -- 2. a fault stops what is queued ---------------------------------------------------------------


async def test_a_latched_fault_drops_the_queued_moves() -> None:
    async with rig_api(1.0) as (sup, _, api, audit):
        assert sup.rig is not None
        z0 = gripper_mm(sup)[2]
        rig = sup.rig

        async def err_from_the_fourth() -> None:
            # The unit errs once three DW have reached it (the 4th exchange fails).
            await until(lambda: sum(r.startswith(b"DW") for _, r in audit.arrived["arm"]) >= 3)
            rig.set_fault("arm", "error")

        trigger = asyncio.create_task(err_from_the_fourth())
        sent = []
        for _ in range(40):
            sent.append(asyncio.create_task(api.post("arm/move_by", {"dz_mm": -5})))
            await asyncio.sleep(0.01)
        results = await asyncio.gather(*sent)
        await trigger
        sup.rig.clear_faults()
        await until(lambda: sup.devices["arm"].fault is not None, 5, "arm faulted")
        t_fault = audit.barred[0][0]
        await asyncio.sleep(0.5)
        z = gripper_mm(sup)[2]
        await asyncio.sleep(1.0)
        report("arm: 40 move_by dz -5 at 100/s, the unit errs from the 4th",
               motion_sent_after_fault=motion_after(audit, "arm", t_fault),
               z_drop_mm=round(float(z0 - gripper_mm(sup)[2]), 1),
               accepted=sum(1 for s, _ in results if s == 200))  # fmt: skip
        assert gripper_mm(sup)[2] == pytest.approx(z, abs=0.01)
        assert z > z0 - 5 * 4 - 4  # three moves and the one in flight at most
        assert 2 <= sum(1 for s, _ in results if s == 200) <= 4, [s for s, _ in results]
        clean(audit)


# -- 3. limits checked against the position the move starts from -----------------------------------


async def test_concurrent_relative_moves_are_checked_one_after_the_other() -> None:
    async with rig_api(0.0) as (sup, _, api, audit):
        assert sup.rig is not None
        arm = await asyncio.gather(
            api.post("arm/move_by", {"dz_mm": -95}), api.post("arm/move_by", {"dz_mm": -95})
        )
        stand = await asyncio.gather(
            *(api.post("stand/move_by", {"left_mm": 300}) for _ in range(3))
        )
        report("arm: 2 concurrent move_by dz -95 from z 200; stand: 3 move_by left 300",
               arm_statuses=sorted(s for s, _ in arm), targets_outside=len(audit.violations),
               stand_tripped=sup.rig.stand.referenced != (True, True, True))  # fmt: skip
        assert sorted(s for s, _ in arm) == [200, 422], arm
        assert gripper_mm(sup)[2] > 100
        assert [s for s, _ in stand] == [200, 200, 200]
        assert sup.rig.stand.referenced == (True, True, True), "a limit switch tripped"
        assert stand_mm(sup)[0] == pytest.approx(315.0)
        clean(audit)
        assert audit.targets_checked >= 5


# -- 4. one owner of motion ----------------------------------------------------------------------


async def test_jogs_are_refused_during_a_grasp_and_a_grasp_while_jogs_run() -> None:
    async with rig_api(1.0) as (sup, _ctl, api, audit):
        status, grasp = await api.post("grasp", {})
        assert status == 202, grasp
        await asyncio.sleep(0.5)
        during = [
            (await api.post(path, body))[0]
            for path, body in [
                ("arm/move_by", {"dz_mm": 5}),
                ("ptu/left/move_by", {"pan_deg": 1}),
                ("stand/move_by", {"height_mm": 1}),
                ("arm/jaw", {"mm": 10}),
            ]
        ]
        await api.post("grasp/cancel")
        await ready(sup)
        jogs = [asyncio.create_task(api.post("arm/move_by", {"dz_mm": d})) for d in (-20, 20)]
        await asyncio.sleep(0.05)
        status, err = await api.post("grasp", {})
        await api.post("grasp/cancel")
        report("jogs during a grasp; a grasp while two jogs run",
               jog_statuses=during, grasp_status=status)  # fmt: skip
        assert during == [409, 409, 409, 409]
        assert status == 409 and "in flight" in err["error"]["message"], err
        assert [s for s, _ in await asyncio.gather(*jogs)] == [200, 200]
        clean(audit)


async def test_three_hundred_alternating_concurrent_ptu_jogs_end_where_they_began() -> None:
    # 300 requests at once keep the loop busy: replies may come later than the 1 s the
    # fault tests allow, which is not what this test is about.
    async with rig_api(0.0, timeout_s=5.0) as (sup, _, api, audit):
        ptu = sup.devices["ptu_left"]
        start = ptu.position()["pan_deg"]
        jogs = [api.post("ptu/left/move_by", {"pan_deg": 0.5 if i % 2 == 0 else -0.5})
                for i in range(300)]  # fmt: skip
        results = await asyncio.gather(*jogs)
        refused = sorted({(s, str(b)[:200]) for s, b in results if s != 200})
        assert refused == []
        await until(lambda: not sup.rig.ptu_left.pan.moving(), 5)  # type: ignore[union-attr]
        await asyncio.sleep(0.3)  # a poll
        report(
            "300 alternating concurrent PTU jogs of ±0.5°",
            end_offset_deg=round(abs(ptu.position()["pan_deg"] - start), 3),
        )
        assert abs(ptu.position()["pan_deg"] - start) < 0.06  # one position is 0.0514°
        clean(audit)


# -- 5. cancel leaves the arm ready --------------------------------------------------------------


async def _grasp(api: Api, ctl: ControlService) -> dict[str, Any]:
    status, body = await api.post("grasp", {})
    assert status == 202, body
    await ctl.wait(body["id"])
    return await api.get(f"grasp/{body['id']}")


async def _grasp_again_if_missed(sup: Supervisor, api: Api, ctl: ControlService) -> dict[str, Any]:
    """A grasp, and one more from the start if it did not succeed, as an operator would:
    what this test judges is the cut that follows, not the success rate (now and then a
    grasp of the embedded rig ends lost or missed; the experiments measure how often)."""
    done = await _grasp(api, ctl)
    if done["outcome"] != "succeeded":
        print("a grasp missed, tried again:", done["outcome"], done.get("reason"))
        await _put_back(sup, api)
        done = await _grasp(api, ctl)
    return done


async def _put_back(sup: Supervisor, api: Api) -> None:
    """The object back on its post, the arm home, jaws open (between trials)."""
    assert sup.rig is not None
    status, _ = await api.post("arm/jaw/open")
    assert status == 200
    status, r = await api.post(
        "arm/move_to", dict(zip(("x_mm", "y_mm", "z_mm"), HOME_MM, strict=True))
    )
    assert status == 200, r
    sup.rig.place_object(300.0, 0.0, 40.0)


async def test_cancel_at_twenty_random_instants_leaves_the_arm_ready() -> None:
    rng = random.Random(14)
    async with rig_api(0.5) as (sup, ctl, api, audit):
        arm = sup.devices["arm"]
        faulted, succeeded = 0, 0
        for i in range(20):
            status, body = await api.post("grasp", {})
            assert status == 202, body
            await asyncio.sleep(rng.uniform(0.05, 4.0))
            status, _ = await api.post("grasp/cancel")
            assert status == 200
            grasp = await api.get(f"grasp/{body['id']}")
            if arm.fault is not None:
                faulted += 1
                report("cancel at 20 random instants (stopped at the first fault)",
                       arm_faulted=faulted, of=i + 1, fault=arm.fault)  # fmt: skip
            assert grasp["outcome"] in ("cancelled", "succeeded", "failed"), grasp
            assert arm.fault is None and sup.rig is not None and sup.rig.arm.error_state == 0, (
                i, arm.fault, grasp)  # fmt: skip
            await ready(sup, 10)
            # ... and the next grasp succeeds.
            await _put_back(sup, api)
            done = await _grasp(api, ctl)
            assert done["outcome"] == "succeeded", (i, done.get("reason"), done.get("phase"))
            succeeded += 1
            await _put_back(sup, api)
        report("cancel at 20 random instants", arm_faulted=faulted, of=20,
               next_grasp_succeeded=succeeded)  # fmt: skip
        clean(audit)


async def test_home_right_after_reset_works_or_is_refused_cleanly() -> None:
    async with rig_api(1.0) as (sup, _, api, audit):
        outcomes = []
        for delay in (0.0, 0.2, 1.0):
            await api.post("stop", {"reason": "test"})
            assert (await api.post("reset"))[0] == 200
            await asyncio.sleep(delay)
            status, _ = await api.post("home")
            with contextlib.suppress(AssertionError):
                await ready(sup, 30)
            outcomes.append((status, [d.name for d in sup.devices.values() if d.fault]))
            if outcomes[-1][1]:
                await reset_and_wait(api, sup)
        report(
            "home 0 / 0.2 / 1 s after stop + reset",
            statuses=[s for s, _ in outcomes],
            faulted=[f for _, f in outcomes],
        )
        for status, faulted in outcomes:
            assert status in (200, 202, 409) and faulted == [], outcomes
        clean(audit)


# -- 6. random bursts ----------------------------------------------------------------------------

JOG = st.one_of(
    st.tuples(st.just("arm/move_by"), st.fixed_dictionaries({"dz_mm": st.floats(-120, 120)})),
    st.tuples(
        st.just("arm/move_to"),
        st.fixed_dictionaries(
            {"x_mm": st.floats(150, 420), "y_mm": st.floats(-200, 200), "z_mm": st.floats(-20, 320)}
        ),
    ),
    st.tuples(
        st.sampled_from(["ptu/left/move_by", "ptu/right/move_by"]),
        st.fixed_dictionaries({"pan_deg": st.floats(-200, 200)}),
    ),
    st.tuples(st.just("stand/move_by"), st.fixed_dictionaries({"left_mm": st.floats(-400, 400)})),
    st.tuples(st.just("stand/move_to"), st.fixed_dictionaries({"height_mm": st.floats(-50, 900)})),
)
ACTION = st.one_of(
    JOG.map(lambda j: ("jog", *j)),
    st.just(("stop", "stop", {"reason": "burst"})),
    st.just(("reset", "reset", {})),
    st.just(("cancel", "grasp/cancel", {})),
    st.just(("grasp", "grasp", {})),
)
BURST = st.lists(st.tuples(ACTION, st.floats(0.0, 0.6)), min_size=3, max_size=12)


@pytest.fixture(scope="module")
def burst_rig() -> Any:
    bg = BackgroundDaemon(rig_config(0.5), vergence=True)
    try:
        runner, base = bg.run(serve_api(bg.sup, bg.ctl, TOKEN))
        audit = Audit(bg.sup)
        yield bg, base, audit
        audit.close()
        bg.run(runner.cleanup())
    finally:
        bg.close()


def test_random_bursts_of_moves_stops_resets_cancels_and_grasps(burst_rig) -> None:
    bg, base, audit = burst_rig
    counts: dict[str, int] = {}

    async def fire(actions: list[tuple[tuple[Any, ...], float]]) -> None:
        async with aiohttp.ClientSession() as session:
            api = Api(session, base)

            async def one(action: tuple[Any, ...], at: float) -> None:
                await asyncio.sleep(at)
                status, _ = await api.post(action[1], action[2])
                key = f"{action[0]} {status}"
                counts[key] = counts.get(key, 0) + 1
                assert status < 500 or status in (502, 503), (action, status)

            await asyncio.gather(*(one(a, at) for a, at in actions))
            with contextlib.suppress(Exception):
                await asyncio.wait_for(bg.ctl.wait(), 30)
            # Back to a ready rig for the next example.
            await api.post("grasp/cancel")
            await api.post("reset")
            await ready(bg.sup, 30)
            assert bg.sup.rig is not None
            bg.sup.rig.clear_faults()

    @settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
    @given(BURST)
    def burst(actions: list[tuple[tuple[Any, ...], float]]) -> None:
        bg.run(fire(actions), timeout=120)
        assert audit.motion_while_barred() == []
        assert audit.violations == []

    burst()
    assert audit.targets_checked > 50, audit.targets_checked
    assert any(k.startswith("stop") for k in counts) and any(
        k.startswith("jog 200") for k in counts
    )
    assert len(audit.barred) >= 3, audit.barred
    assert not math.isinf(audit.barred[-1][1])


async def test_a_place_cancelled_or_stopped_at_random_instants_leaves_the_rig_safe() -> None:
    """A place cut short by a cancel or an e-stop at a random instant: no motion while
    barred, no fault after a cancel, held exactly while the jaws were not told to open,
    and the next grasp works (after a release if it still held the object)."""
    rng = random.Random(19)
    # Replies within 5 s: what is checked is where motion stops, not a loaded machine's pace.
    # At a quarter of real speed a place lasts a few seconds: the instants fall inside it.
    async with rig_api(0.25, timeout_s=5.0) as (sup, ctl, api, audit):
        arm = sup.devices["arm"]
        outcomes = []
        await ready(sup)
        for i in range(6):
            await _put_back(sup, api)
            done = await _grasp_again_if_missed(sup, api, ctl)
            assert done["outcome"] == "succeeded", (i, done.get("reason"), done.get("phase"))
            target = {"x_mm": 260.0, "y_mm": 45.0 if i % 2 else -45.0, "z_mm": 0.0}
            status, body = await api.post("place", target)
            assert status == 202, body
            await asyncio.sleep(rng.uniform(0.0, 0.8))
            stop = i % 2 == 1
            phase = (await api.get(f"place/{body['id']}"))["phase"]
            status, _ = await api.post("stop" if stop else "grasp/cancel")
            assert status == 200
            place = await api.get(f"place/{body['id']}")
            outcomes.append((place["outcome"], phase))
            assert place["state"] == "done", place
            assert place["outcome"] in ("faulted" if stop else "cancelled", "placed"), place
            if stop:
                assert sup.estopped
                await reset_and_wait(api, sup)
            else:
                assert arm.fault is None and sup.rig is not None
                assert sup.rig.arm.error_state == 0
                await ready(sup, 10)
            held = (await api.get("held"))["held"]
            assert (held is None) == (arm.jaw_mm != 0.0), (held, arm.jaw_mm)
            if held is not None:
                status, r = await api.post("release")
                assert status == 202, r
                await ctl.wait_place(r["id"])
        await _put_back(sup, api)
        done = await _grasp_again_if_missed(sup, api, ctl)
        assert done["outcome"] == "succeeded", done
        print("place outcomes (outcome, phase when cut):", outcomes)
        clean(audit)
