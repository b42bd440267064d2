"""Devices by type: a config table's ``type`` picks a registered driver, and a type from
outside ``server`` (tests/fake_arm: a folder and one registry line) drives a grasp."""

from __future__ import annotations

import asyncio

import pytest
from fake_arm.driver import FakeArm
from rig_support import embedded_daemon

from server.control.grasp import Outcome
from server.daemon.config import parse_config
from server.daemon.supervisor import Supervisor
from server.devices import registry
from server.devices.arm.base import ArmBase
from server.devices.errors import NotReady
from server.devices.stand.base import StandBase


@pytest.fixture
def fake_arm_type(monkeypatch: pytest.MonkeyPatch) -> None:
    # The one registry line (undone after the test).
    monkeypatch.setitem(registry.TYPES, "fake_arm", "fake_arm")


def test_every_registered_type_declares_a_device_type() -> None:
    for name in registry.TYPES:
        declared = registry.device_type(name)
        assert declared.config().type == name
        assert declared.family in ("arm", "ptu", "stand")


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


async def test_the_lookup_by_name_and_contract_says_what_is_missing() -> None:
    sup = Supervisor(devices=[])
    assert sup.find("arm", ArmBase) is None
    with pytest.raises(NotReady, match="the rig has no stand named 'stand'"):
        sup.device("stand", StandBase)
