"""Devices by type: a config table's ``type`` picks a registered driver, and a type from
outside ``server`` (tests/fake_arm: a folder and one registry line) drives a grasp."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from fake_arm.driver import FakeArm
from fake_camera import FakeCameraConfig
from rig_support import embedded_daemon

from server import composition
from server.control.grasp import Outcome
from server.daemon.config import parse_config
from server.daemon.supervisor import Supervisor
from server.devices import names, registry
from server.devices.arm.base import ArmBase
from server.devices.errors import NotReady
from server.devices.events import EventBus
from server.devices.stand.base import StandBase
from server.tables import ConfigError


@pytest.fixture
def fake_arm_type(monkeypatch: pytest.MonkeyPatch) -> None:
    # The one registry line (undone after the test).
    monkeypatch.setitem(registry.TYPES, "fake_arm", "fake_arm")


def test_every_registered_type_declares_a_device_type() -> None:
    for name in registry.TYPES:
        declared = registry.device_type(name)
        assert declared.config().type == name
        assert declared.family in ("arm", "ptu", "stand", "camera")


def test_an_unknown_type_names_the_known_ones() -> None:
    with pytest.raises(KeyError, match=r"did you mean 'isel'\? known: dperception, isel"):
        registry.device_type("iesl")


def test_a_type_is_registered_once() -> None:
    with pytest.raises(ValueError, match="already registered"):
        registry.register("isel", "somewhere.else")


async def test_a_registered_arm_type_is_driven_through_a_grasp(fake_arm_type: None) -> None:
    cfg = parse_config({"rig": {"time_scale": 0.0}, "devices": {"arm": {"type": "fake_arm"}}})
    assert cfg.devices["arm"].jaw_max_mm == 30.0
    async with embedded_daemon(cfg) as (sup, ctl):
        arm = sup.device("arm", ArmBase)
        assert isinstance(arm, FakeArm)
        assert sup.snapshot()["devices"]["arm"]["kind"] == "arm"
        record = ctl.start_grasp("adaptive")
        await asyncio.wait_for(ctl.wait(record.id), 60)
        assert record.outcome == Outcome.SUCCEEDED, record.reason
        # Driven through the contract, the fake's own answers included.
        assert {"move_by", "gripper_yaw_rad", "search_poses"} <= set(arm.calls)
        assert any(c.startswith("set_jaw") for c in arm.calls)
        assert sup.rig.truth().objects[0].held


def test_a_camera_type_and_a_device_type_stay_in_their_tables() -> None:
    with pytest.raises(ConfigError, match=r"'type' in \[devices.arm\]: 'opencv' is a camera"):
        parse_config({"devices": {"arm": {"type": "opencv"}}})
    with pytest.raises(ConfigError, match=r"'type' in \[cameras.left\]: 'isel' is a stand"):
        parse_config({"cameras": {"left": {"type": "isel"}}})
    with pytest.raises(ConfigError, match=r"did you mean 'opencv'"):
        parse_config({"cameras": {"right": {"type": "opencvv"}}})
    with pytest.raises(ConfigError, match=r"unknown key 'middle' in \[cameras\]"):
        parse_config({"cameras": {"middle": {}}})


async def test_a_registered_camera_type_is_built_from_its_table(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setitem(registry.TYPES, "fake_camera", "fake_camera")
    table = {"type": "fake_camera", "square_at": [300, 200], "fps": 10.0}
    cfg = parse_config(
        {"rig": {"simulated": False}, "cameras": {"left": table}} | {"devices": _ported()}
    )
    left = cfg.cameras.left
    assert isinstance(left, FakeCameraConfig) and left.square_at == (300, 200)
    assert cfg.cameras.right.type == "opencv"  # the other side keeps its default
    with pytest.raises(ConfigError, match=r"unknown key 'square' in \[cameras.left\]"):
        parse_config({"cameras": {"left": {"type": "fake_camera", "square": 1}}})
    built = composition.cameras(cfg, EventBus())
    assert [type(c).__name__ for c in built] == ["FakeCamera", "OpenCvCamera"]
    camera = built[0]
    await camera.start()
    try:
        frame = await camera.wait_frame(0.0, 5.0)
        bright = np.argwhere(frame.image > 128)
        assert bright.min(axis=0).tolist() == [200, 300]  # rows (v), columns (u)
    finally:
        await camera.close()


def _ported() -> dict[str, dict[str, object]]:
    """Every default device on a (never opened) port, as a real-hardware config has."""
    return {n: {"serial": {"port": f"/dev/null-{n}"}} for n in names.SERIAL}


async def test_the_lookup_by_name_and_contract_says_what_is_missing() -> None:
    sup = Supervisor(devices=[])
    assert sup.find("arm", ArmBase) is None
    with pytest.raises(NotReady, match="the rig has no stand named 'stand'"):
        sup.device("stand", StandBase)
