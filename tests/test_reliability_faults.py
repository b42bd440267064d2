"""The fault matrix: every serial device and camera, every fault its simulator can play, each
injected during a grasp's approach.

In every cell: the daemon stays up, the grasp ends ``faulted`` naming the device, every device
stops, the API reports the fault and keeps it latched after the cause has gone, and after
``POST reset`` a grasp succeeds again. Each cell writes a row for docs/reliability.md (see
reliability_support).
"""

from __future__ import annotations

import asyncio
import time
from typing import Any

import pytest
from conftest import until
from reliability_support import (
    CAMERAS,
    SERIAL,
    TxRecorder,
    any_moving,
    daemon,
    emulators_moving,
    hang_up,
    ready,
    record,
    rig_config,
    set_speed,
)

from server.api.app import make_app
from server.api.settings import ApiSettings
from server.control.grasp import Outcome

pytestmark = pytest.mark.slow  # `make test-fast` leaves this file out

TOKEN = "reliability-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
TIMEOUT_S = 1.0
ARM_MOVE_TIMEOUT_S = 2.0
SLOW_S = 2.5
"""The slow reply: beyond every command timeout of the matrix's config (1 s; 2 s for the
arm's wait on a motion)."""

SERIAL_FAULTS = {
    "no_answer": "no_answer",
    "garbage": "garbage",
    "disconnect": "disconnect",
    "error_reply": "error",
    "slow_reply": "delay",
}
CAMERA_FAULTS = ("no_frames", "frozen", "black")
CELLS = [(d, f) for d in SERIAL for f in SERIAL_FAULTS] + [
    (c, f) for c in CAMERAS for f in CAMERA_FAULTS
]


async def _state(client: Any) -> dict[str, Any]:
    resp = await client.get("/api/v1/state")
    assert resp.status == 200
    data: dict[str, Any] = await resp.json()
    return data


async def _hang_up_mid_move(rig: Any, injected: dict[str, Any]) -> None:
    await until(lambda: rig.arm.moving, 5, "the arm moving")
    await asyncio.sleep(0.05)
    injected["mid_move"] = rig.arm.moving
    hang_up(rig.arm)
    injected["t"] = time.monotonic()


async def _stops(sup: Any, rig: Any, observe_s: float) -> float:
    """Watches for ``observe_s``: seconds from now to the last sign of motion (0.0: none at
    all), a device MOVING, a simulated unit in motion or the arm's pose changing."""
    start = time.monotonic()
    last_active = 0.0
    pose = rig.arm.reported_pose().tolist()
    while (now := time.monotonic()) - start < observe_s:
        new_pose = rig.arm.reported_pose().tolist()
        if any_moving(sup) or emulators_moving(rig) or new_pose != pose:
            last_active = now - start
        pose = new_pose
        await asyncio.sleep(0.01)
    return last_active


def _link_proven(sup: Any, tx: TxRecorder, device: str, since: float) -> bool:
    """The device is connected again and an exchange begun after ``since`` was answered: a
    command that went out before the cause was cleared (a swallowed poll) has failed by then,
    so that a reset does not race that doomed check of the link (see docs/reliability.md)."""
    dev = sup.devices[device]
    if device in CAMERAS:
        return bool(dev.connected)
    return bool(dev.connected) and tx.answered_since(device, since)


@pytest.mark.parametrize(("device", "fault"), CELLS, ids=[f"{d}-{f}" for d, f in CELLS])
async def test_fault_during_the_approach(aiohttp_client, device: str, fault: str) -> None:
    cfg = rig_config(timeout_s=TIMEOUT_S, arm_move_timeout_s=ARM_MOVE_TIMEOUT_S)
    async with daemon(cfg) as (sup, ctl):
        rig = sup.rig
        assert rig is not None
        client = await aiohttp_client(make_app(sup, control=ctl, settings=ApiSettings(TOKEN)))
        tx = TxRecorder(sup)
        row: dict[str, Any] = {"device": device, "mode": fault}
        mode = SERIAL_FAULTS.get(fault, fault)
        injected: dict[str, Any] = {}

        def inject(kind: str, data: dict[str, Any]) -> None:
            # At the first repetition's event: the step is computed, its move not yet sent.
            if kind == "grasp_repetition" and data["repetition"] == 1 and not injected:
                injected["repetition"] = 1
                # From here on the rig moves at real speed: the rest of the grasp then takes
                # about 3 s, longer than a fault takes to be found out (a poll and a timeout).
                set_speed(rig, 1.0)
                if (device, fault) == ("arm", "disconnect"):
                    # The arm is about to move: cut its link in the middle of that motion.
                    cut = _hang_up_mid_move(rig, injected)
                    injected["task"] = asyncio.get_running_loop().create_task(cut)
                    return
                rig.set_fault(device, mode, None, SLOW_S)
                injected["t"] = time.monotonic()

        unsubscribe = ctl.subscribe(inject)
        for _ in range(2):
            # Vision alone very rarely loses the object before the first repetition (about one
            # grasp in 50 on a loaded machine); then nothing was injected: grasp again.
            grasp = ctl.start_grasp()
            await asyncio.wait_for(ctl.wait(grasp.id), 60)
            if injected:
                break
        t_end = time.monotonic()
        unsubscribe()
        if not injected:
            set_speed(rig, 0.0)
        assert "t" in injected, f"the grasp ended before the fault went in: {grasp.reason}"
        if "mid_move" in injected:
            assert injected["mid_move"], "the arm had stopped before its link was cut"
            row["mode"] = "disconnect (mid-motion)"
        row |= {
            "outcome": grasp.outcome,
            "reason": grasp.reason,
            "detect_s": round(t_end - injected["t"], 3),
            "repetitions": len(grasp.repetitions),
        }
        try:
            # Clear outcome, naming the device.
            assert grasp.outcome == Outcome.FAULTED, grasp.reason
            assert device in (grasp.reason or ""), grasp.reason

            # Everything stops: no device moving (driver state and simulator truth), the arm's
            # pose still, and no motion command written after the outcome. A slow unit may
            # still run a command it was sent before, as late as its delay: watched that long.
            observe_s = SLOW_S + 1.0 if fault == "slow_reply" else 1.0
            still_after = await _stops(sup, rig, observe_s)
            late = tx.motion_since(t_end + 0.05)
            row["stopped_after_s"] = round(still_after, 2)
            row["halted"] = still_after <= observe_s - 0.5 and not late
            assert still_after <= observe_s - 0.5, f"moving {still_after:.2f} s after the outcome"
            assert not late, late

            set_speed(rig, 0.0)  # stopped: back to instant motion for the rest

            # The daemon is up and reports the fault over the API.
            state = await _state(client)
            dev = state["devices"][device]
            row["api_fault"] = dev["state"] == "faulted" and bool(dev["last_fault"])
            assert dev["state"] == "faulted" and dev["fault"], dev
            assert dev["last_fault"] and dev["last_fault"]["message"], dev
            assert not state["ready"]
            assert state["tasks"]["vergence"]["state"] == "running"

            # Latched: the cause goes, the device comes back, the fault stays until reset.
            rig.clear_faults()
            t_clear = time.monotonic()
            await until(lambda: _link_proven(sup, tx, device, t_clear), 15, f"{device} back")
            state = await _state(client)
            row["latched"] = state["devices"][device]["state"] == "faulted"
            assert row["latched"], state["devices"][device]
            with pytest.raises(Exception, match="not ready"):
                ctl.start_grasp()

            resp = await client.post("/api/v1/reset", headers=AUTH)
            assert resp.status == 200
            await ready(sup, 30)
            outcomes = []
            for _ in range(2):
                # One more try only for a vision outcome, which the matrix is not about; the
                # table keeps every attempt.
                again = ctl.start_grasp()
                await asyncio.wait_for(ctl.wait(again.id), 60)
                outcomes.append(str(again.outcome))
                if again.outcome not in (Outcome.LOST_TARGET, Outcome.TIMED_OUT):
                    break
            row["recovered"] = again.outcome == Outcome.SUCCEEDED
            row["recovery"] = ", ".join(outcomes)
            row["recovery_repetitions"] = len(again.repetitions)
            assert again.outcome == Outcome.SUCCEEDED, again.reason
        finally:
            tx.close()
            record("fault_matrix", row)


MOVES = {
    "ptu_left": lambda d: d["ptu_left"].move_to(0.9, -0.4),
    "stand": lambda d: d["stand"].move_to(height_mm=200.0),
    "arm": lambda d: d["arm"].move_to(280.0, 120.0, 250.0),
}


@pytest.mark.parametrize("device", list(MOVES))
async def test_link_cut_in_the_middle_of_a_move(device: str) -> None:
    """At real speed, the link hung up while the unit is in motion (a jog, not a grasp: the
    stand and the heads hardly move in one)."""
    async with daemon(rig_config(1.0), vergence=False) as (sup, _):
        rig = sup.rig
        assert rig is not None
        emu = rig.emulators[device]
        move = asyncio.create_task(MOVES[device](sup.devices))
        await until(lambda: device in emulators_moving(rig), 5, f"{device} moving")
        await asyncio.sleep(0.1)
        hang_up(emu)
        t0 = time.monotonic()
        with pytest.raises(Exception, match=device):
            await asyncio.wait_for(move, 10)
        detect_s = time.monotonic() - t0
        dev = sup.devices[device]
        assert dev.fault is not None and not dev.connected
        still_after = await _stops(sup, rig, 3.0)
        others = [n for n in SERIAL if n != device]
        assert not [n for n in others if sup.devices[n].state.value == "moving"]
        # A PTU that loses its link completes the move it was given (its controller runs
        # on; nothing can halt it without the link); the stand's controller and the arm's drive
        # unit lose power with it (the emulators' power cycle) and stop at once.
        record("mid_move_disconnect", {
            "device": device, "detected_s": round(detect_s, 3), "fault": dev.fault,
            "unit_stopped_after_s": round(still_after, 2),
        })  # fmt: skip
        if device != "ptu_left":
            assert still_after < 0.2
        else:
            assert still_after < 2.5  # the rest of its move, no more
        # Back: latched until reset, then homed again (instantly: re-homing at real speed
        # takes the stand's reference run, ten seconds).
        set_speed(rig, 0.0)
        rig.clear_faults()
        await until(lambda: sup.devices[device].connected, 10, f"{device} reconnected")
        assert sup.devices[device].fault is not None
        await sup.reset()
        await ready(sup)
        assert sup.devices[device].homed
