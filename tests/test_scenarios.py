"""Scenario files: strict keys, each key against the rig's truth, reproducible trials."""

from __future__ import annotations

import asyncio
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import wait_ready
from rig_support import fast_config
from scenario_support import measure_stripes
from test_movemaster_emulator import Client

from server.cli import main
from server.composition import rig_factory
from server.control.loops import make_estimator
from server.daemon.control import ControlService
from server.daemon.supervisor import Supervisor
from server.devices import names
from server.devices.arm.base import ArmBase
from server.devices.arm.kinematics import ArmGeometry, in_workspace
from server.experiments.scenario import ModelErrors, Scenario, TrialSpec, load_scenario, trials
from server.experiments.trial import make_rig, run_trial
from server.sim.arm import ArmPlay
from server.sim.clock import SimClock
from server.sim.emulators.movemaster import MovemasterEmulator
from server.sim.head import aim_angles, camera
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


# -- loading --------------------------------------------------------------------------------

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def test_paper_toml_is_the_default_protocol_and_hard_toml_loads() -> None:
    assert load_scenario(SCENARIOS / "paper.toml") == Scenario()
    hard = load_scenario(SCENARIOS / "hard.toml")
    assert not hard.start.aimed and hard.start.gripper == "anywhere"
    assert hard.arm.repeatability_mm == 0.3 and hard.protocol.disturb_at == (1, 3)


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ("[start]\naimd = false\n", r"aimd.*aimed"),
        ('[start]\ngripper = "far"\n', "gripper"),
        ("[scene]\ndistractor = [1, 2]\n", r"distractor\b.*distractors"),
        ('[scene]\nshapes = ["sphere"]\n', "shapes"),
        ("[scene]\nobject_diameter_mm = [20.0, 10.0]\n", "object_diameter_mm"),
        ("[imaging]\nnoise = [1.0, 2.0]\n", r"noise.*noise_sigma"),
        ("[imaging]\nlight = [0.1, 1.0]\n", "light"),
        ("[arm]\nrepeatability = 0.3\n", r"repeatability.*repeatability_mm"),
        ("[arm]\nbacklash_deg = -1.0\n", "backlash_deg"),
        ("[protocol]\ndisturb_at = [0, 2]\n", "disturb_at"),
        ("[lights]\nlight = [1.0, 1.0]\n", "lights"),
    ],
)
def test_every_table_refuses_unknown_keys_and_bad_values(
    tmp_path: Path, text: str, named: str
) -> None:
    f = tmp_path / "s.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=named):
        load_scenario(f)


def _with(text: str, tmp_path: Path) -> Scenario:
    f = tmp_path / "s.toml"
    f.write_text(text)
    return load_scenario(f)


# -- each key against the rig's truth ------------------------------------------------------


def _angle_off_object_deg(rig: SimRig) -> list[float]:
    """Each camera's optical axis against its line of sight to the object (truth)."""
    truth = rig.truth()
    assert truth.target is not None
    o = np.array(truth.target.centroid_mm)
    out = []
    for cam in truth.cameras.values():
        sight = o - np.array(cam.centre_mm)
        cos = float(np.dot(sight, cam.optical_axis) / np.linalg.norm(sight))
        out.append(math.degrees(math.acos(min(1.0, cos))))
    return out


def test_start_not_aimed_leaves_the_heads_off_the_object(tmp_path: Path) -> None:
    aimed = [a for s in trials(Scenario(), 4, 3) for a in _angle_off_object_deg(_rig(s))]
    sc = _with("[start]\naimed = false\nhead_offset_deg = 20.0\n", tmp_path)
    off = [a for s in trials(sc, 4, 3) for a in _angle_off_object_deg(_rig(s))]
    assert max(aimed) < 6.0  # ±3° in pan and tilt, plus the mounting's offsets
    assert max(off) > 12.0 and max(off) < 30.0  # ±20° each, up to 28° together


def test_start_anywhere_puts_the_gripper_anywhere_clear_of_everything(tmp_path: Path) -> None:
    sc = _with('[start]\ngripper = "anywhere"\n[scene]\ndistractors = [3, 3]\n', tmp_path)
    near = trials(Scenario(), 5, 4)
    anywhere = trials(sc, 5, 4)

    def gap(s: TrialSpec) -> float:
        return float(np.linalg.norm(np.subtract(s.gripper_start_mm, s.object_base_mm)))

    assert max(map(gap, near)) < 110.0 < max(map(gap, anywhere))
    for s in anywhere:
        p = np.array(s.gripper_start_mm)
        assert in_workspace(ArmGeometry(), (*p, 0.0, 0.0))[0]
        for o in _rig(s).truth().objects:  # truth: every object, the object's post included
            horizontal = float(np.hypot(*(p[:2] - np.array(o.base_mm[:2]))))
            assert horizontal > 45.0 or p[2] - 20.0 > o.centroid_mm[2] + 10.0, (s.index, o)


def test_distractors_stand_on_the_table_bright_and_dark_some_close(tmp_path: Path) -> None:
    sc = _with("[scene]\ndistractors = [3, 5]\n", tmp_path)
    close = bright = dark = 0
    for s in trials(sc, 2, 6):
        rig = _rig(s)
        truth = rig.truth()
        assert 4 <= len(truth.objects) <= 6 and len(truth.objects) == 1 + len(s.distractors)
        target = np.array(truth.objects[0].base_mm[:2])
        for d, o in zip(s.distractors, truth.objects[1:], strict=True):
            assert o.base_mm[2] == pytest.approx(0.0, abs=0.5)  # on the table, at rest
            edge = np.hypot(*(np.array(o.base_mm[:2]) - target)) - d.size_mm / 2
            close += edge < 60.0
            grey = _grey_at(rig, np.add(o.centroid_mm, (0.0, 0.0, d.height_mm / 2)))
            if d.brightness > 0.5:
                bright += 1
                assert grey > 150 and d.size_mm > s.object_diameter_mm  # larger than the object
            else:
                dark += 1
                assert grey < 42 + 45  # below the segmentation's contrast over the table
    assert close and bright and dark


def test_shapes_and_diameters_are_the_objects_built(tmp_path: Path) -> None:
    sc = _with('[scene]\nshapes = ["box"]\nobject_diameter_mm = [12.0, 19.0]\n', tmp_path)
    sizes = set()
    for s in trials(sc, 2, 8):
        rig = _rig(s)
        assert rig.truth().objects[0].shape == "box"
        model = rig.backend._ensure()[0]  # type: ignore[attr-defined]
        half = model.geom("object0").size
        assert half[0] * 2e3 == pytest.approx(s.object_diameter_mm)
        assert 12.0 <= s.object_diameter_mm <= 19.0
        sizes.add(round(s.object_diameter_mm, 3))
    assert len(sizes) == 6


def test_imaging_keys_change_the_frames(tmp_path: Path) -> None:
    sc = _with(
        "[imaging]\nlight = [0.7, 0.7]\nnoise_sigma = [6.0, 6.0]\nblur_px = [1.5, 1.5]\n",
        tmp_path,
    )
    (base,) = trials(Scenario(), 1, 9)[:1]
    (changed,) = trials(sc, 1, 9)[:1]
    a, b = _rig(base), _rig(changed)
    clean_a, _ = a.render("left", noise=False)
    clean_b, _ = b.render("left", noise=False)
    noisy_b, _ = b.render("left")
    table = clean_a < 60  # the dark table, most of the frame
    ratio = clean_b[table].astype(float).mean() / clean_a[table].astype(float).mean()
    assert ratio == pytest.approx(0.7, abs=0.03)
    noise = noisy_b.astype(float) - clean_b.astype(float)
    assert noise[table].std() == pytest.approx(6.0, rel=0.15)
    # Blur: the steepest step in the frame (an object's or a stripe's edge) is flatter.
    assert _steepest(clean_b) / 0.7 < 0.8 * _steepest(clean_a)


def _steepest(img: np.ndarray) -> float:
    return float(np.abs(np.diff(img.astype(float), axis=1)).max())


def test_disturb_at_is_drawn_per_trial_and_strikes_there(tmp_path: Path) -> None:
    sc = _with("[protocol]\ndisturb_at = [1, 3]\n", tmp_path)
    specs = trials(sc, 6, 2)
    assert {s.disturb_at for s in specs} == {1, 2, 3}
    spec = next(s for s in specs if s.disturb_at == 2)
    r = asyncio.run(run_trial(spec, "paper", sc.protocol, "stand_moved", gain=0.9))
    assert r.disturbed_at == 2 and r.repetitions > 2, r


# -- the arm's play ------------------------------------------------------------------------


async def test_arm_lands_within_its_repeatability_and_backlash_shows_on_reversal(
    tmp_path: Path,
) -> None:
    target = b"MP 300.0,20.0,100.0,0.0,0.0"
    sides = (b"MP 270.0,-10.0,80.0,0.0,0.0", b"MP 330.0,50.0,120.0,0.0,0.0")

    async def landings(play: ArmPlay | None, name: str) -> tuple[np.ndarray, np.ndarray]:
        emu = MovemasterEmulator(SimClock(0.0), 5, play=play)
        c = Client(await emu.start(tmp_path / name))
        await c.open()
        try:
            assert await c.ask(b"NT", b"ER") == b"0\r\n"
            true, reported = [], []
            for k in range(12):
                assert await c.ask(sides[k % 2], target, b"ER") == b"0\r\n"
                true.append(emu.gripper_pose().position.copy())
                reported.append(await c.where())
            return np.array(true), np.array(reported)
        finally:
            await c.close()
            await emu.close()

    exact, rep0 = await landings(None, "exact")
    assert np.ptp(exact, axis=0).max() < 1e-9  # the same counts, the same place
    shaky, rep1 = await landings(ArmPlay(ArmGeometry(), 0.3, 0.0, seed=1), "shaky")
    spread = np.linalg.norm(shaky - exact[0], axis=1)
    assert spread.max() <= 0.3 + 1e-6 and spread.min() < spread.max() and spread.max() > 0.1
    lash, rep2 = await landings(ArmPlay(ArmGeometry(), 0.0, 0.2, seed=1), "lash")
    # From the two sides the joints reverse: two places, each the same every time.
    assert np.ptp(lash[0::2], axis=0).max() < 1e-9 and np.ptp(lash[1::2], axis=0).max() < 1e-9
    assert 0.2 < float(np.linalg.norm(lash[0] - lash[1])) < 3.0
    # The encoders, and so WH, see none of it.
    np.testing.assert_array_equal(rep0, rep1)
    np.testing.assert_array_equal(rep0, rep2)


# -- reproducibility -----------------------------------------------------------------------


def test_hard_trials_are_a_function_of_their_seed() -> None:
    sc = load_scenario(SCENARIOS / "hard.toml")
    specs = trials(sc, 1, 21)

    def run() -> list[dict]:
        out = []
        for spec in specs:
            r = asyncio.run(run_trial(spec, "lsq", sc.protocol, "ptu_bumped", gain=0.9)).as_dict()
            r.pop("wall_s")
            out.append(r)
        return out

    first = run()
    assert all(r["outcome"] != "error" for r in first), first
    assert run() == first


def _rig(spec: TrialSpec) -> SimRig:
    rig = make_rig(spec)
    rig.initialize()
    return rig


def _grey_at(rig: SimRig, point: np.ndarray) -> float:
    """The noise-free grey level at a point, seen by the left camera aimed at it."""
    axes = rig.stand.axes_mm()
    pan, tilt = aim_angles(rig.world.head, "left", point, axes)
    cam = camera(rig.world.head, "left", pan, tilt, axes)
    img, _ = rig.renderers["left"].render(cam, rig.world.solids(), noise=False)
    u, v = np.round(cam.project(point[None])[0]).astype(int)
    return float(img[v - 1 : v + 2, u - 1 : u + 2].mean())


def test_the_json_names_the_scenario_and_holds_every_key(tmp_path: Path) -> None:
    out = tmp_path / "d.json"
    code = main(
        ["experiment", "disturbance", "--scenario", str(SCENARIOS / "hard.toml"),
         "--trials-per-range", "1", "--method", "lsq", "--kinds", "ptu_bumped",
         "--json", str(out)]
    )  # fmt: skip
    assert code == 0
    meta = json.loads(out.read_text())["meta"]
    assert meta["scenario_name"] == "hard"
    content = meta["scenario_content"]
    assert content["start"] == {"aimed": False, "gripper": "anywhere", "head_offset_deg": 20.0}
    assert content["ranges"]["aim_error_deg"] == 3.0  # the defaults it ran with, too


def test_the_moved_object_disturbance_keeps_the_trials_object(tmp_path: Path) -> None:
    sc = _with('[scene]\nshapes = ["box"]\nobject_diameter_mm = [18.0, 18.0]\n', tmp_path)
    rig = _rig(trials(sc, 1, 3)[0])
    before = rig.truth().objects[0]
    rig.disturb("object_moved")
    after = rig.truth().objects[0]
    assert after.shape == "box" and rig.backend.objects[0].size_mm[0] == 18.0
    moved = np.subtract(after.base_mm[:2], before.base_mm[:2])
    assert float(np.hypot(*moved)) == pytest.approx(15.0, abs=0.5)


def test_exact_model_errors_are_the_same_in_every_trial() -> None:
    sc = load_scenario(Path(__file__).parent.parent / "scenarios" / "model_errors.toml")
    assert sc.model.exact
    for spec in trials(sc, 3, 1):
        assert spec.gripper.stripe_length_mm == pytest.approx(32.0 * 1.2)
        assert spec.gripper.stripe_width_mm == pytest.approx(4.0 * 1.1)
