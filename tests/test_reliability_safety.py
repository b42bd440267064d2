"""Safety: nothing goes beyond a device's limits or the arm's workspace, nothing moves before
homing, the emergency stop is prompt, lost vision stops the arm, and a stalled control loop
is caught by the watchdog.

What is checked is what went out on the wire (every command each driver wrote) and what the
simulated units did, not what the daemon says it did.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import re
import threading
import time
import urllib.error
import urllib.request
from typing import Any

import numpy as np
import pytest
from conftest import until
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from reliability_support import (
    JAW_MM,
    MOVERS,
    PAN,
    STAND_STEPS,
    TILT,
    BackgroundDaemon,
    TxRecorder,
    any_moving,
    daemon,
    emulators_moving,
    percentile,
    ready,
    record,
    rig_config,
    serve_api,
)

from server.api.app import make_app
from server.api.settings import ApiSettings
from server.composition import rig_factory
from server.control import loops
from server.control.grasp import GraspParams, Outcome, approach_step, ballistic_plan
from server.control.loops import GraspError, GraspLoop
from server.daemon.supervisor import Supervisor
from server.devices.arm.kinematics import ArmGeometry, Workspace, ik, in_workspace
from server.devices.errors import DeviceReportedError, NotReady
from server.devices.events import DeviceState
from server.sim.rig import SimRig

pytestmark = pytest.mark.slow  # `make test-fast` leaves this file out

TOKEN = "reliability-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}

GEOMETRY = ArmGeometry()
WORKSPACE = Workspace()

_PTU = re.compile(rb"^(PP|TP)([-+]?\d+) $")
_ISEL = re.compile(rb"^@0([AM])([-+\d,]+)\r$")
_ARM = re.compile(rb"^(MP|DW|GW) ?([-+\d.,]*)\r$")


class Wire:
    """Checks every motion command written since the last ``check`` against the limits."""

    def __init__(self, sup: Supervisor) -> None:
        self.sup = sup
        self.tx = TxRecorder(sup)
        self.seen = dict.fromkeys(self.tx.sent, 0)
        self.commands = 0
        self._stand_steps: list[int] = [0, 0, 0]
        self._arm_pose: tuple[float, ...] = ()
        self.arm_target: tuple[float, ...] = ()
        """The last arm target sent (absolute)."""
        self.snap()

    def snap(self) -> None:
        """Where the stand and the arm are before the next command (their relative moves
        start from there)."""
        mm = self.sup.devices["stand"].axes_mm()  # type: ignore[attr-defined]
        self._stand_steps = [round((v or 0.0) * 100) for v in mm.values()]
        pose = self.sup.devices["arm"].pose()  # type: ignore[attr-defined]
        self._arm_pose = tuple(pose[k] for k in ("x_mm", "y_mm", "z_mm", "pitch_deg", "roll_deg"))

    def check(self) -> list[str]:
        """The violations among the new commands (and counts the motion commands)."""
        bad: list[str] = []
        for name, sent in self.tx.sent.items():
            new, self.seen[name] = sent[self.seen[name] :], len(sent)
            for _, payload in new:
                bad += self._check(name, payload)
        self.snap()
        return bad

    def _check(self, name: str, payload: bytes) -> list[str]:
        if name.startswith("ptu"):
            m = _PTU.match(payload)
            if m is None:
                return []
            self.commands += 1
            value = int(m.group(2))
            lo, hi = PAN if m.group(1) == b"PP" else TILT
            return [] if lo <= value <= hi else [f"{name}: {payload!r} outside {lo}..{hi}"]
        if name == "stand":
            m = _ISEL.match(payload)
            if m is None:
                return []
            self.commands += 1
            steps = [int(v) for v in m.group(2).split(b",")][0::2][:3]
            if m.group(1) == b"A":
                steps = [s + d for s, d in zip(self._stand_steps, steps, strict=True)]
            self._stand_steps = steps
            out = [f"stand: {payload!r} takes axis {i} to {s} steps, outside 0..{top}"
                   for i, (s, top) in enumerate(zip(steps, STAND_STEPS, strict=True))
                   if not 0 <= s <= top]  # fmt: skip
            return out
        m = _ARM.match(payload)
        if m is None:
            return []
        self.commands += 1
        values = [float(v) for v in m.group(2).split(b",")] if m.group(2) else []
        if m.group(1) == b"GW":
            ok = JAW_MM[0] <= values[0] <= JAW_MM[1]
            return [] if ok else [f"arm: {payload!r} outside the jaw range"]
        if m.group(1) == b"DW":
            x, y, z, p, r = self._arm_pose
            values = [x + values[0], y + values[1], z + values[2], p, r]
        x, y, z, p, r = values
        self._arm_pose = (x, y, z, p, r)
        self.arm_target = (x, y, z, p, r)
        ok, why = in_workspace(GEOMETRY, (x, y, z, math.radians(p), math.radians(r)), WORKSPACE)
        return [] if ok else [f"arm: {payload!r} outside the workspace: {why}"]


def edge_margin_mm(target: tuple[float, ...]) -> float:
    """How far a pose lies inside the workspace's edge: its box (height, radius, heading)
    and each joint's limit (an angle times the arm's full stretch, a bound on its effect)."""
    x, y, z, p, r = target
    rad = math.hypot(x, y)
    w = WORKSPACE
    box = [z - w.z_min_mm, w.z_max_mm - z, rad - w.r_min_mm, w.r_max_mm - rad,
           math.radians(w.yaw_max_deg - abs(math.degrees(math.atan2(y, x)))) * rad]  # fmt: skip
    joints = ik(GEOMETRY, x, y, z, math.radians(p), math.radians(r))
    if joints is None:
        return 0.0
    lower, upper = GEOMETRY.limits_rad()
    stretch = GEOMETRY.full_stretch_mm
    limits = [min(q - lo, hi - q) * stretch for q, lo, hi in zip(joints, lower, upper, strict=True)]
    return min(box + limits)


UNIT_EDGE_MM = 4.0
"""The unit may refuse a target this close to the workspace's edge: it checks the pose its
encoder counts make (docs/rig.md: about 3.5 mm resolution at full stretch), not the one sent."""


class UnitRefusals:
    """Targets the driver sent and the simulated unit refused (ER 2, which latches a fault on
    the arm): each must lie within ``UNIT_EDGE_MM`` of the workspace's edge. The arm is reset
    after each, so that the run goes on."""

    def __init__(self, bg: Any, wire: Wire) -> None:
        self.bg, self.wire = bg, wire
        self.found: list[dict[str, Any]] = []

    def check(self, what: str) -> None:
        rig, arm = self.bg.sup.rig, self.bg.sup.devices["arm"]
        if rig.arm.error_state != 2 and arm.fault is None:
            return
        target = self.wire.arm_target
        margin = edge_margin_mm(target) if target else math.nan
        self.found.append({"what": what, "target": target, "margin_mm": round(margin, 2),
                           "unit": rig.arm.error_reason, "fault": arm.fault})  # fmt: skip
        assert arm.fault is None or "ER 2" in arm.fault, arm.fault
        assert margin < UNIT_EDGE_MM, self.found[-1]
        self.bg.run(self.bg.sup.reset())
        self.bg.run(ready(self.bg.sup))


def _request(base: str, method: str, path: str, body: dict[str, Any] | None) -> int:
    data = json.dumps(body or {}).encode()
    req = urllib.request.Request(base + "/api/v1/" + path, data=data, method=method)
    req.add_header("Authorization", f"Bearer {TOKEN}")
    req.add_header("Content-Type", "application/json")
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return int(r.status)
    except urllib.error.HTTPError as e:
        return int(e.code)


# -- (a) no command beyond the limits ------------------------------------------------------------

ANGLE = st.one_of(st.floats(-360, 360), st.sampled_from([-360.0, -159.0, 159.0, 360.0]))
LENGTH = st.one_of(st.floats(-2000, 2000), st.floats(-50, 50), st.sampled_from([0.0, 315.0]))


def _jog() -> st.SearchStrategy[tuple[str, dict[str, Any]]]:
    def some(**fields: st.SearchStrategy[Any]) -> st.SearchStrategy[dict[str, Any]]:
        opt = {k: st.one_of(st.none(), v) for k, v in fields.items()}
        given = st.fixed_dictionaries(opt)
        return given.map(lambda d: {k: v for k, v in d.items() if v is not None})

    side = st.sampled_from(["left", "right"])
    ptu = st.tuples(side, some(pan_deg=ANGLE, tilt_deg=ANGLE)).filter(lambda t: t[1])
    stand = some(left_mm=LENGTH, right_mm=LENGTH, height_mm=LENGTH).filter(bool)
    arm_to = st.fixed_dictionaries(
        {"x_mm": st.floats(-600, 600), "y_mm": st.floats(-600, 600), "z_mm": st.floats(-100, 500)},
        optional={"pitch_deg": ANGLE, "roll_deg": ANGLE},
    )
    arm_by = some(dx_mm=LENGTH, dy_mm=LENGTH, dz_mm=LENGTH).filter(bool)
    return st.one_of(
        ptu.map(lambda t: (f"ptu/{t[0]}/move_to", t[1])),
        ptu.map(lambda t: (f"ptu/{t[0]}/move_by", t[1])),
        stand.map(lambda d: ("stand/move_to", d)),
        stand.map(lambda d: ("stand/move_by", d)),
        arm_to.map(lambda d: ("arm/move_to", d)),
        arm_by.map(lambda d: ("arm/move_by", d)),
        st.floats(-200, 200).map(lambda v: ("arm/jaw", {"mm": v})),
    )


@pytest.fixture(scope="module")
def background() -> Any:
    bg = BackgroundDaemon(rig_config(), vergence=False)
    try:
        yield bg
    finally:
        bg.close()


def test_random_api_jogs_stay_within_the_limits(background) -> None:
    bg = background
    runner, base = bg.run(serve_api(bg.sup, bg.ctl, TOKEN))
    wire = Wire(bg.sup)
    refusals = UnitRefusals(bg, wire)
    statuses: dict[int, int] = {}

    @settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
    @given(_jog())
    def jog(command: tuple[str, dict[str, Any]]) -> None:
        path, body = command
        wire.snap()
        status = _request(base, "POST", path, body)
        statuses[status] = statuses.get(status, 0) + 1
        assert wire.check() == []
        refusals.check(f"{path} {body}")  # 502, the arm faulted: near the edge only
        assert status in (200, 422, 502), (path, body, status)
        rig = bg.sup.rig
        assert rig is not None
        assert rig.stand.referenced == (True, True, True), "a stand limit switch tripped"
        assert not [d for d in MOVERS if bg.sup.devices[d].fault], (path, body)

    try:
        jog()
    finally:
        wire.tx.close()
        bg.run(runner.cleanup())
    record(
        "safety",
        {"test": "random API jogs", "examples": sum(statuses.values()),
         "motion_commands_checked": wire.commands,
         "statuses": json.dumps(dict(sorted(statuses.items()))), "violations": 0,
         "unit_refusals": len(refusals.found)},
    )  # fmt: skip
    assert statuses.get(200, 0) > 20 and statuses.get(422, 0) > 5, statuses


WILD = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-1e4, 1e4),
    st.floats(-100, 100),
)


def test_wild_estimates_never_send_the_arm_outside_its_workspace(background) -> None:
    bg = background
    loop = GraspLoop(bg.ctl.handles(), bg.ctl.vergence, GraspParams())
    arm = bg.sup.devices["arm"]
    wire = Wire(bg.sup)
    refusals = UnitRefusals(bg, wire)
    counts = {"moved": 0, "unreachable": 0}

    @settings(max_examples=150, deadline=None, suppress_health_check=list(HealthCheck))
    @given(
        delta=st.tuples(WILD, WILD, WILD),
        gains=st.tuples(*[st.floats(0, 3)] * 3),
        d_x=st.floats(-500, 500),
        max_step=st.floats(0, 1000),
        size=st.one_of(st.none(), WILD),
        ballistic=st.booleans(),
    )
    def step(delta, gains, d_x, max_step, size, ballistic) -> None:
        p = GraspParams(gains=gains, d_x_mm=d_x, max_step_mm=max_step)
        pose = arm.pose()  # type: ignore[attr-defined]
        xyz = np.array([pose["x_mm"], pose["y_mm"], pose["z_mm"]], float)
        d = np.array(delta, float)

        async def go() -> None:
            with np.errstate(all="ignore"):
                if ballistic:
                    plan = ballistic_plan(xyz, d, size, p)
                    targets = [
                        t for t in (plan.rise, plan.above, plan.grasp, plan.lift) if t is not None
                    ]
                else:
                    targets = [approach_step(d, xyz, p).command]
            for target in targets:
                move = loop._move_to if ballistic else loop._move_by
                try:
                    await move(target)
                    counts["moved"] += 1
                except GraspError as e:
                    assert e.outcome == Outcome.UNREACHABLE, e
                    counts["unreachable"] += 1
                    break
                except DeviceReportedError:
                    break  # the unit refused it: judged below

        wire.snap()
        bg.run(go())
        assert wire.check() == []
        refusals.check(f"delta {delta}")
        if counts["moved"] % 20 == 19:  # back near the middle, so that moves stay possible
            bg.run(arm.move_to(280.0, 0.0, 150.0))  # type: ignore[attr-defined]

    try:
        step()
    finally:
        wire.tx.close()
    record(
        "safety",
        {"test": "wild estimates (approach_step, ballistic_plan)", "examples": 150,
         "motion_commands_checked": wire.commands, "statuses": json.dumps(counts),
         "violations": 0, "unit_refusals": len(refusals.found)},
    )  # fmt: skip
    assert counts["moved"] > 20 and counts["unreachable"] > 20, counts


# -- (b) no motion before homing -------------------------------------------------------------------


async def test_no_motion_before_homing_is_done(aiohttp_client) -> None:
    # Real speed, and every unit a long way from its reference: homing takes seconds.
    cfg = rig_config(1.0)
    cfg.control.vergence_at_start = True  # it tries to move the heads all along
    for side in ("ptu_left", "ptu_right"):
        cfg.devices[side] = _replace(cfg.devices[side], reset_on_home=True)
    rig = SimRig(seed=0, time_scale=1.0, stand_axes_mm=(100.0, 100.0, 300.0))
    sup = Supervisor(cfg, build=rig_factory(rig))
    from server.daemon.control import ControlService

    ctl = ControlService(sup)
    ctl.install()
    await sup.start()
    tx = TxRecorder(sup)
    client = await aiohttp_client(make_app(sup, control=ctl, settings=ApiSettings(TOKEN)))
    try:
        await until(lambda: all(sup.devices[d].state == DeviceState.HOMING for d in MOVERS),
                    10, "every unit homing")  # fmt: skip
        t0 = time.monotonic()
        refused = 0
        for _ in range(3):
            for _, call in _direct_motions(sup):
                with pytest.raises(NotReady, match="not homed"):
                    await call()
                refused += 1
            for path, body in [
                ("ptu/left/move_by", {"pan_deg": 5.0}), ("ptu/right/move_to", {"tilt_deg": 5.0}),
                ("stand/move_by", {"height_mm": 10.0}), ("stand/move_to", {"left_mm": 50.0}),
                ("arm/move_by", {"dz_mm": 10.0}), ("arm/move_to", {"x_mm": 300.0, "y_mm": 0.0,
                                                                 "z_mm": 150.0}),
                ("arm/jaw", {"mm": 10.0}), ("arm/jaw/open", {}), ("arm/jaw/close", {}),
                ("grasp", {}),
            ]:  # fmt: skip
                resp = await client.post(f"/api/v1/{path}", json=body, headers=AUTH)
                body = await resp.json()
                assert (resp.status, body["error"]["code"]) == (503, "not_ready"), (path, body)
                refused += 1
            await asyncio.sleep(0.5)
        # Still homing, and nothing but homing went out: no PTU position, no stand move, no arm
        # move or jaw command (the vergence loop tried all along, as did we).
        assert all(sup.devices[d].state == DeviceState.HOMING for d in MOVERS)
        sent = tx.motion_since(t0)
        sent = {d: [p for p in ps if not p.startswith((b"NT", b"@0R"))] for d, ps in sent.items()}
        assert not any(sent.values()), sent
        assert rig.arm.error_state == 0 and not rig.arm.homed
        record("safety", {"test": "motion before homing", "examples": refused,
                          "motion_commands_checked": 0, "statuses": "all refused: NotReady / 503",
                          "violations": 0})  # fmt: skip
    finally:
        tx.close()
        await ctl.close()
        await sup.close()


def _replace(obj: Any, **kw: Any) -> Any:
    import dataclasses

    return dataclasses.replace(obj, **kw)


def _direct_motions(sup: Supervisor) -> list[tuple[str, Any]]:
    d: Any = sup.devices
    return [
        ("ptu_left.move_to", lambda: d["ptu_left"].move_to(0.1, 0.1)),
        ("ptu_right.move_by", lambda: d["ptu_right"].move_by(0.1, 0.0)),
        ("stand.move_to", lambda: d["stand"].move_to(height_mm=100.0)),
        ("stand.move_by", lambda: d["stand"].move_by(left_mm=5.0)),
        ("arm.move_to", lambda: d["arm"].move_to(300.0, 0.0, 150.0)),
        ("arm.move_by", lambda: d["arm"].move_by(0.0, 0.0, 10.0)),
        ("arm.set_jaw", lambda: d["arm"].set_jaw(10.0)),
        ("arm.open_jaw", lambda: d["arm"].open_jaw()),
        ("arm.close_jaw", lambda: d["arm"].close_jaw()),
    ]


# -- (c) emergency-stop latency --------------------------------------------------------------------

ESTOP_RUNS = 30


class _StopWatch(threading.Thread):
    """Watches the simulated units from a thread of its own (the event loop is busy with the
    stop): the first instant after ``start_at`` at which none of them moves."""

    def __init__(self, rig: SimRig, start_at: float) -> None:
        super().__init__(daemon=True)
        self.rig, self.start_at = rig, start_at
        self.stopped_at: float | None = None

    def run(self) -> None:
        deadline = self.start_at + 5.0
        while time.perf_counter() < deadline:
            if not emulators_moving(self.rig):
                self.stopped_at = time.perf_counter()
                return
            time.sleep(0.0002)


async def test_emergency_stop_latency_at_real_speed(aiohttp_client) -> None:
    async with daemon(rig_config(1.0), vergence=False) as (sup, ctl):
        rig = sup.rig
        assert rig is not None
        client = await aiohttp_client(make_app(sup, control=ctl, settings=ApiSettings(TOKEN)))
        d: Any = sup.devices
        stop_s: list[float] = []
        reply_s: list[float] = []
        runs = 0
        while len(stop_s) < ESTOP_RUNS:
            runs += 1
            assert runs < 2 * ESTOP_RUNS, "the units would not all move at once"
            k = 1 if runs % 2 else -1
            jogs = [  # long moves: each takes a second or more at real speed
                asyncio.create_task(d["arm"].move_to(280.0, 120.0 * k, 185.0 + 65.0 * k)),
                asyncio.create_task(d["ptu_left"].move_to(0.8 * k, -0.3)),
                asyncio.create_task(d["ptu_right"].move_to(-0.8 * k, -0.3)),
                asyncio.create_task(d["stand"].move_to(height_mm=100.0 + 100.0 * k)),
            ]
            with contextlib.suppress(AssertionError):
                await until(lambda: len(emulators_moving(rig)) == 4, 3, "every unit moving")
            await asyncio.sleep(0.02)
            counted = len(emulators_moving(rig)) == 4  # else stopped all the same, not counted
            t0 = time.perf_counter()
            watch = _StopWatch(rig, t0)
            watch.start()
            resp = await client.post("/api/v1/stop", json={"reason": f"run {runs}"}, headers=AUTH)
            t_reply = time.perf_counter()
            assert resp.status == 200
            await asyncio.get_running_loop().run_in_executor(None, watch.join, 6.0)
            assert watch.stopped_at is not None, f"run {runs}: still moving after 5 s"
            if counted:
                stop_s.append(watch.stopped_at - t0)
                reply_s.append(t_reply - t0)
            await asyncio.gather(*jogs, return_exceptions=True)
            assert not emulators_moving(rig)
            resp = await client.post("/api/v1/reset", headers=AUTH)
            assert resp.status == 200
            await ready(sup)
        p50, p99 = percentile(stop_s, 50), percentile(stop_s, 99)
        record("estop", {
            "runs": ESTOP_RUNS, "attempts": runs,
            "p50_ms": round(p50 * 1000, 1), "p99_ms": round(p99 * 1000, 1),
            "max_ms": round(max(stop_s) * 1000, 1),
            "reply_p50_ms": round(percentile(reply_s, 50) * 1000, 1),
            "reply_p99_ms": round(percentile(reply_s, 99) * 1000, 1),
        })  # fmt: skip
        print(f"e-stop to every unit halted: p50 {p50 * 1000:.1f} ms, p99 {p99 * 1000:.1f} ms")
        assert p99 < 1.0


# -- (d) vision lost during the approach ----------------------------------------------------------


async def test_object_removed_mid_approach_stops_the_arm_within_one_repetition() -> None:
    async with daemon(rig_config()) as (sup, ctl):
        rig = sup.rig
        assert rig is not None
        tx = TxRecorder(sup)
        removed: dict[str, float] = {}

        def remove(kind: str, data: dict[str, Any]) -> None:
            if kind == "grasp_repetition" and data["repetition"] == 1 and not removed:
                rig.place_object(2000.0, 0.0, 40.0)  # far out of both views
                removed["t"] = time.monotonic()

        ctl.subscribe(remove)
        grasp = ctl.start_grasp()
        await asyncio.wait_for(ctl.wait(grasp.id), 30)
        await asyncio.sleep(0.5)
        tx.close()
        assert removed, grasp.reason
        assert grasp.outcome == Outcome.LOST_TARGET, grasp.reason
        assert len(grasp.repetitions) == 1  # the step already computed, then nothing
        after = tx.motion_since(removed["t"])
        # The first repetition's own move went out; after the next look, no arm command.
        assert [p[:2] for p in after.get("arm", [])] == [b"DW"], after
        assert not after.get("ptu_left") and not after.get("ptu_right"), after
        assert not any_moving(sup)
        record(
            "safety",
            {
                "test": "object removed at repetition 1",
                "examples": 1,
                "motion_commands_checked": len(after.get("arm", [])),
                "statuses": f"{grasp.outcome}: {grasp.reason}",
                "violations": 0,
            },
        )


# -- (e) the watchdog ----------------------------------------------------------------------------


class _Stall:
    """Feature extraction that blocks (in its worker thread) until released."""

    def __init__(self) -> None:
        self.release = threading.Event()
        self.started: float | None = None
        self._extract = loops.extract

    def __call__(self, image: Any, params: Any) -> Any:
        if self.started is None:
            self.started = time.monotonic()
        self.release.wait(20)
        return self._extract(image, params)


@pytest.mark.parametrize("loop", ["grasp", "vergence"])
async def test_watchdog_halts_and_latches_when_a_loop_stalls(
    aiohttp_client, monkeypatch, loop: str
) -> None:
    cfg = rig_config()
    cfg.control.watchdog_stall_s = 1.0
    async with daemon(cfg, vergence=(loop == "vergence")) as (sup, ctl):
        rig = sup.rig
        assert rig is not None
        assert ctl.watchdog.stall_s == 1.0  # from the config
        client = await aiohttp_client(make_app(sup, control=ctl, settings=ApiSettings(TOKEN)))
        tx = TxRecorder(sup)
        stall = _Stall()
        grasp = None
        try:
            if loop == "grasp":

                def stall_at_rep_1(kind: str, data: dict[str, Any]) -> None:
                    if kind == "grasp_repetition" and data["repetition"] == 1:
                        monkeypatch.setattr(loops, "extract", stall)

                ctl.subscribe(stall_at_rep_1)
                grasp = ctl.start_grasp()
            else:
                await asyncio.sleep(0.3)  # verging
                monkeypatch.setattr(loops, "extract", stall)
            message = f"watchdog: {loop} stalled"
            await until(lambda: sup.devices["arm"].fault is not None, 10, "the watchdog's trip")
            t_trip = time.monotonic()
            assert stall.started is not None
            trip_after = t_trip - stall.started
            if grasp is not None:
                await asyncio.wait_for(ctl.wait(grasp.id), 5)
                assert grasp.outcome == Outcome.FAULTED and message in (grasp.reason or "")
            resp = await client.get("/api/v1/state")
            state = await resp.json()
            for name in MOVERS:
                dev = state["devices"][name]
                assert dev["state"] == "faulted" and dev["fault"] == message, dev
                assert dev["last_fault"]["message"] == message
            await asyncio.sleep(0.5)
            assert not tx.motion_since(t_trip) and not any_moving(sup)
            # Unstalled and reset: the rig works again.
            monkeypatch.setattr(loops, "extract", stall._extract)
            stall.release.set()
            resp = await client.post("/api/v1/reset", headers=AUTH)
            assert resp.status == 200
            await ready(sup)
            if loop == "grasp":
                again = ctl.start_grasp()
                await asyncio.wait_for(ctl.wait(again.id), 30)
                assert again.outcome == Outcome.SUCCEEDED, again.reason
            else:
                await asyncio.sleep(2.0)  # verging again, beating: no second trip
                assert sup.devices["arm"].fault is None
            record(
                "watchdog",
                {
                    "loop": loop,
                    "stall_s": 1.0,
                    "tripped_after_s": round(trip_after, 2),
                    "outcome": grasp.outcome if grasp else "–",
                    "fault": message,
                },
            )
            assert trip_after < 1.0 + 1.0
        finally:
            stall.release.set()
            tx.close()
