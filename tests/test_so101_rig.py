"""The simulated SO-101 rig: one bus pty for ten servos, its config, a grasp over the API."""

from __future__ import annotations

import asyncio
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import api_support
import numpy as np
import pytest
from api_support import AUTH, ready
from conftest import until, wait_ready
from feetech_support import SdkClient

from server.composition import rig_factory
from server.daemon.config import ConfigError, load_config, parse_config
from server.daemon.control import ControlService
from server.daemon.supervisor import Supervisor
from server.devices.events import DeviceState
from server.sim.so101 import ARM_IDS, NOMINAL_ZERO, STEP_RAD, So101Rig
from server.simserve.service import SimService

ROOT = Path(__file__).resolve().parents[1]
make_client_fixture = api_support.make_client_fixture


def so101_config(**rig: object) -> object:
    return parse_config({"rig": {"kind": "so101", "time_scale": 0.0, **rig}})


def test_the_so101_rig_kind_has_its_own_devices() -> None:
    cfg = so101_config()
    kinds = {n: c.type for n, c in cfg.devices.items()}  # type: ignore[attr-defined]
    assert kinds == {"ptu_left": "sts_pan_tilt", "ptu_right": "sts_pan_tilt", "arm": "so101"}
    assert cfg.devices["ptu_right"].ids == (9, 10)  # type: ignore[attr-defined]


def test_the_example_configs_load(tmp_path: Path) -> None:
    hw = load_config(ROOT / "config/so101.toml")
    ports = {c.serial.port for c in hw.devices.values()}
    assert len(ports) == 1 and hw.rig.kind == "so101"  # one bus for all three
    ports_file = tmp_path / "ports.json"
    given = {"bus": "/dev/pts/x", "camera_left": "http://l", "camera_right": "http://r"}
    ports_file.write_text(json.dumps({**given, "control": "http://c"}))
    text = (ROOT / "config/so101-external-sim.toml").read_text()
    cfg_path = tmp_path / "ext.toml"
    cfg_path.write_text(text.replace("/tmp/graspd-sim/ports.json", str(ports_file)))
    ext = load_config(cfg_path)
    assert {c.serial.port for c in ext.devices.values()} == {"/dev/pts/x"}
    assert ext.cameras.left.source == "http://l"
    ports_file.write_text(json.dumps({"arm": "/dev/pts/x"}))
    with pytest.raises(ConfigError, match="lacks a string 'bus'"):
        load_config(cfg_path)


async def test_graspd_sim_so101_serves_ten_servos_on_one_bus(tmp_path: Path) -> None:
    service = SimService(kind="so101", time_scale=0.0, workdir=tmp_path)
    ports = await service.start()
    try:
        assert set(ports) == {"bus", "camera_left", "camera_right", "control"}
        sdk = SdkClient(ports["bus"])  # the vendor's own SDK, on the simulator's pty
        try:
            assert [await sdk.ping(i) for i in range(1, 11)] == [777] * 10
            here = await sdk.sync_read_positions(list(range(1, 11)))
            assert set(here) == set(range(1, 11))
        finally:
            await sdk.close()
    finally:
        await service.close()


def test_the_true_zeros_are_unknown_within_five_degrees() -> None:
    offsets = []
    for seed in range(20):
        rig = So101Rig(seed=seed, time_scale=0.0, physics="kinematic")
        offsets += [(rig.true_zero[i] - NOMINAL_ZERO) * STEP_RAD for i in ARM_IDS]
    deg = np.degrees(offsets)
    assert np.all(np.abs(deg) <= 5.0) and np.std(deg) > 2.0  # drawn across the range
    wider = So101Rig(seed=0, time_scale=0.0, physics="kinematic", joint_zero_deg=10.0)
    assert max(abs(wider.true_zero[i] - NOMINAL_ZERO) * STEP_RAD for i in ARM_IDS) > math.radians(5)


async def test_a_bus_fault_latches_every_device_on_it_and_reset_clears_it() -> None:
    sup = Supervisor(so101_config(), build=rig_factory())  # type: ignore[arg-type]
    await sup.start()
    try:
        await wait_ready(sup)
        rig = sup.rig
        assert isinstance(rig, So101Rig)
        # The driver's pose is the nominal model's: with the zeros off, not where P is.
        arm = sup.devices["arm"]
        reported = np.array([arm.pose()[k] for k in ("x_mm", "y_mm", "z_mm")])
        true = np.array(rig.truth().gripper.position_mm)
        assert np.linalg.norm(reported - true) > 1.0
        rig.set_fault("bus", "no_answer")
        await until(lambda: all(sup.devices[n].state == DeviceState.FAULTED
                                for n in ("arm", "ptu_left", "ptu_right")), 15.0)  # fmt: skip
        rig.clear_faults()
        await sup.reset()
        await wait_ready(sup)
    finally:
        await sup.close()


@pytest.mark.slow
async def test_serve_rig_so101_grasps_over_the_api(make_client) -> None:  # type: ignore[no-untyped-def]
    sup = Supervisor(so101_config(), build=rig_factory())  # type: ignore[arg-type]
    ctl = ControlService(sup)
    ctl.install()
    await sup.start()
    try:
        await ready(sup)
        api = await make_client(sup, ctl)
        resp = await api.post("/api/v1/grasp", json={"method": "adaptive"}, headers=AUTH)
        assert resp.status == 202, await resp.text()
        grasp = (await resp.json())["id"]
        deadline = time.monotonic() + 120
        while True:
            body = await (await api.get(f"/api/v1/grasp/{grasp}")).json()
            if body["state"] == "done" or time.monotonic() > deadline:
                break
            await asyncio.sleep(0.1)
        assert body["outcome"] == "succeeded", body
        target = sup.rig.truth().target  # type: ignore[union-attr]
        assert target is not None and target.held and target.base_mm[2] > 40.0 + 30.0
    finally:
        await ctl.close()
        await sup.close()


@pytest.mark.slow
def test_serve_refuses_a_rig_the_config_contradicts(tmp_path: Path) -> None:
    paper = tmp_path / "paper.toml"
    paper.write_text('[rig]\nkind = "paper"\n')
    proc = subprocess.run(
        [sys.executable, "-m", "server", "serve", "--rig", "so101", "--config", str(paper)],
        capture_output=True, text=True, timeout=60, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 2 and "--rig so101" in proc.stderr


def test_the_fiducial_stripes_do_not_move_with_the_jaws() -> None:
    from server.sim.scene import LABEL_STRIPE_A, LABEL_STRIPE_B, GripperGeometry, gripper_solids

    plate = GripperGeometry(stripe_frame_mm=32.0)

    def stripes(opening: float, g: GripperGeometry) -> list[np.ndarray]:
        solids = gripper_solids(np.zeros(3), 0.3, 0.0, 0.0, opening, g)
        marks = (LABEL_STRIPE_A, LABEL_STRIPE_B)
        return [s.centre for s in solids if any(lb in marks for lb in s.labels)]

    for opening in (0.0, 10.0, 25.0):
        a, b = stripes(opening, plate)
        assert np.linalg.norm(a - b) == pytest.approx(32.0 + 4.0)  # frame + a jaw's thickness
    a0, b0 = stripes(0.0, GripperGeometry())
    a1, b1 = stripes(25.0, GripperGeometry())
    assert np.linalg.norm(a1 - b1) - np.linalg.norm(a0 - b0) == pytest.approx(25.0)


def _http(port: int, method: str, path: str, body: object = None) -> tuple[int, dict]:  # type: ignore[type-arg]
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(f"http://127.0.0.1:{port}/api/v1/{path}", data, method=method)
    req.add_header("Authorization", AUTH["Authorization"])
    if data is not None:
        req.add_header("Content-Type", "application/json")
    try:
        with urllib.request.urlopen(req, timeout=5) as r:
            return r.status, json.loads(r.read())
    except urllib.error.HTTPError as e:
        return e.code, json.loads(e.read())
    except OSError:
        return 0, {}


@pytest.mark.slow
def test_graspd_serve_rig_so101_grasps_over_http(tmp_path: Path) -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    token = AUTH["Authorization"].removeprefix("Bearer ")
    cmd = [sys.executable, "-m", "server", "serve", "--rig", "so101", "--port", str(port),
           "--viz-port", "0", "--time-scale", "0", "--token", token]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, cwd=tmp_path, env=env, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while True:
            assert proc.poll() is None, proc.communicate()[1]
            status, state = _http(port, "GET", "state")
            devices = state.get("devices", {})
            if status == 200 and devices and all(d["state"] == "ready" for d in devices.values()):
                break
            assert time.monotonic() < deadline, state
            time.sleep(0.5)
        assert {n: d["kind"] for n, d in devices.items() if d["kind"] != "camera"} == {
            "ptu_left": "ptu", "ptu_right": "ptu", "arm": "arm"}  # fmt: skip
        status, started = _http(port, "POST", "grasp", {"method": "adaptive"})
        assert status == 202, started
        while True:
            _, grasp = _http(port, "GET", f"grasp/{started['id']}")
            if grasp.get("state") == "done":
                break
            assert time.monotonic() < deadline + 120, grasp
            time.sleep(0.5)
        assert grasp["outcome"] == "succeeded", grasp
        _, truth = _http(port, "GET", "sim/truth")
        assert truth["objects"][0]["state"] == "held"
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()


async def test_an_arm_whose_zeros_put_the_object_out_of_level_reach_grasps_it_tilted(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """Trial 1000040 of scenarios/so101.toml: this arm's true zeros put P some 50 mm above
    where its nominal model says, so the reference point lies at nominal z -24 mm, below the
    floor the workspace once had (22 mm) and beyond the shoulder's reach with the gripper
    level. The grasp's floor is the arm's own, and the last steps go with the gripper
    pitched down 10°, which the estimate is told."""
    from server.experiments.scenario import load_scenario, trials
    from server.experiments.trial import run_trial

    sc = load_scenario(ROOT / "scenarios" / "so101.toml")
    spec = next(s for s in trials(sc, 100, 1) if s.seed == 1000040)
    with caplog.at_level("INFO", logger="graspd.control"):
        r = await run_trial(spec, "lsq", sc.protocol, None, gain=1.0)
    assert r.success, r.reason
    assert "event=tilted pitch_deg=-10" in caplog.text
    assert r.error_mm is not None and r.error_mm < 10.0  # the truth's, at the loop's end
