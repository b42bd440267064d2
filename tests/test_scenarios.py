"""Scenario files: strict keys, each key against the rig's truth, reproducible trials."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest
from conftest import wait_ready
from rig_support import fast_config
from scenario_support import measure_stripes

from server.composition import rig_factory
from server.control.loops import make_estimator
from server.daemon.control import ControlService
from server.daemon.supervisor import Supervisor
from server.devices import names
from server.devices.arm.base import ArmBase
from server.experiments.scenario import ModelErrors, Scenario, load_scenario, trials
from server.experiments.trial import make_rig
from server.sim.rig import SimRig
from server.sim.scene import GripperGeometry
from server.tables import ConfigError

# -- [model] ------------------------------------------------------------------------------


def test_model_errors_load_strictly(tmp_path: Path) -> None:
    f = tmp_path / "m.toml"
    f.write_text("[model]\nstripe_length_error = 0.03\njaw_depth_error = 0.05\n")
    m = load_scenario(f).model
    assert (m.stripe_length_error, m.stripe_spacing_error, m.jaw_depth_error) == (0.03, 0, 0.05)
    f.write_text("[model]\nstripe_lenght_error = 0.03\n")
    with pytest.raises(ConfigError, match=r"stripe_lenght_error.*stripe_length_error"):
        load_scenario(f)
    f.write_text("[model]\njaw_depth_error = -0.1\n")
    with pytest.raises(ConfigError, match="jaw_depth_error"):
        load_scenario(f)


def test_model_errors_draw_the_true_jaws_per_trial_and_nothing_else() -> None:
    exact = trials(Scenario(), 4, seed=5)
    assert all(s.gripper == GripperGeometry() for s in exact)
    sc = replace(Scenario(), model=ModelErrors(0.05, 0.1, 0.08))
    off = trials(sc, 4, seed=5)
    nominal = GripperGeometry()
    lengths = {s.gripper.stripe_length_mm for s in off}
    assert len(lengths) == len(off)  # drawn per trial
    for a, b in zip(exact, off, strict=True):
        g = b.gripper
        assert abs(g.stripe_length_mm / nominal.stripe_length_mm - 1) <= 0.05
        assert abs(g.jaw_thickness_mm / nominal.jaw_thickness_mm - 1) <= 0.1
        assert abs(g.jaw_height_mm / nominal.jaw_height_mm - 1) <= 0.08
        # Everything else the trial draws is where it was (a stream of its own).
        assert replace(b, gripper=nominal) == a


def test_the_true_jaws_are_rendered_and_felt_off_nominal() -> None:
    """Against the renderer's labels and MuJoCo's compiled model: longer stripes, wider
    apart, deeper jaws."""
    nominal = GripperGeometry()
    built = nominal.off_nominal(0.1, 0.25, 0.2)
    a, b = (
        measure_stripes(SimRig(seed=3, time_scale=0.0)),
        measure_stripes(SimRig(seed=3, time_scale=0.0, gripper=built)),
    )
    assert b.length_px / a.length_px == pytest.approx(1.1, abs=0.01)
    # Stripe centres: opening + jaw thickness apart (32 + 4 mm nominal, 32 + 5 mm built).
    assert b.spacing_px / a.spacing_px == pytest.approx(37 / 36, abs=0.003)
    rig = SimRig(seed=3, time_scale=0.0, gripper=built)
    model = rig.backend._ensure()[0]  # type: ignore[attr-defined]
    for name in ("jaw_left", "jaw_right"):
        half = model.geom(name).size
        assert half[1] * 2e3 == pytest.approx(5.0) and half[2] * 2e3 == pytest.approx(21.6)


async def test_the_controller_is_told_the_nominal_jaws() -> None:
    spec = trials(replace(Scenario(), model=ModelErrors(0.05, 0.1, 0.08)), 1, seed=2)[0]
    assert spec.gripper != GripperGeometry()
    rig = make_rig(spec)
    sup = Supervisor(fast_config(), build=rig_factory(rig))
    ctl = ControlService(sup)
    await sup.start()
    try:
        await wait_ready(sup)
        assert sup.device(names.ARM, ArmBase).info()["stripe_length_mm"] == 32.0
        params = ctl.params()
        assert (params.stripe_length_mm, params.jaw_depth_mm) == (32.0, 18.0)
        assert make_estimator("lsq").stripe_width_mm == 4.0  # G_w − opening
        assert rig.world.gripper == spec.gripper  # while the world draws the built ones
    finally:
        await ctl.close()
        await sup.close()


def test_exact_model_errors_are_the_same_in_every_trial() -> None:
    sc = load_scenario(Path(__file__).parent.parent / "scenarios" / "model_errors.toml")
    assert sc.model.exact
    for spec in trials(sc, 3, 1):
        assert spec.gripper.stripe_length_mm == pytest.approx(32.0 * 1.2)
        assert spec.gripper.stripe_width_mm == pytest.approx(4.0 * 1.1)
