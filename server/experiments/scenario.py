"""What a trial randomises (everything the controller does not know) and the protocol.

A scenario file (TOML, ``load_scenario``; the keys in ``scenarios/README.md``) overrides
any of it: ``[ranges]``, ``[model]`` and ``[protocol]`` tables with the field names below,
converted as strictly as the daemon's config (``server.tables``): unknown keys are refused,
naming the key and the file.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from server.devices.arm.kinematics import ArmGeometry, in_workspace
from server.sim.camera_model import Intrinsics
from server.sim.head import HeadParams, Mounting, StandPlacement
from server.sim.scene import GripperGeometry, SceneObject
from server.tables import load

Span = tuple[float, float]


@dataclass(frozen=True)
class Ranges:
    """Uniform ranges a trial draws from (min, max), or ± half-widths."""

    fx_px: Span = (1350.0, 1650.0)
    """Focal length in pixels (a 10-13 mm lens on the CCIR sensor)."""
    aspect: Span = (0.98, 1.02)
    """Pixel aspect ratio fy / fx."""
    principal_offset_px: float = 12.0
    """± offset of the principal point from the image centre."""
    k1: Span = (-0.25, 0.0)
    """First radial distortion coefficient."""
    k2: Span = (0.0, 0.05)
    centre_offset_lateral_mm: float = 8.0
    """± optical centre offset across the optical axis from the pan/tilt axes' crossing."""
    centre_offset_axial_mm: Span = (-60.0, -30.0)
    """Optical centre offset along the optical axis (below the axes)."""
    roll_deg: float = 1.5
    """± camera mounting roll."""
    stand_yaw_deg: float = 2.5
    """± misalignment of the baseline with the robot's y axis."""
    stand_y_mm: float = 20.0
    """± stand offset along y."""
    stand_height_mm: Span = (150.0, 450.0)
    """The vertical ISEL axis: cameras 550-850 mm above the table."""
    carriage_mm: Span = (40.0, 200.0)
    """Each horizontal ISEL axis: baseline 280-600 mm."""
    ptu_zero_deg: float = 0.5
    """± pan-tilt calibration zero offsets."""
    aim_error_deg: float = 3.0
    """± how far off the object the operator left the heads pointing."""
    object_x_mm: Span = (240.0, 330.0)
    object_y_mm: Span = (-70.0, 70.0)
    object_z_mm: Span = (25.0, 90.0)
    """Height of the post the object stands on."""
    kin_error_scale: Span = (0.5, 1.5)
    """Scale of the arm's link-length and joint-zero errors (1: ±1 mm, ±0.2°)."""
    start_radial_mm: Span = (50.0, 90.0)
    """The gripper starts this far before the object, toward the base."""
    start_lateral_mm: float = 25.0
    start_height_mm: Span = (5.0, 40.0)
    """... and this far above it."""


@dataclass(frozen=True)
class ModelErrors:
    """± relative errors of what the controller is told against the rig as built, each
    drawn per trial (uniform): the true jaws are off the nominal ones the arm driver and
    GraspParams report (G_l 32 mm, G_w − opening 4 mm, jaw depth 18 mm). 0: exact."""

    stripe_length_error: float = 0.0
    """G_l: the stripes' length."""
    stripe_spacing_error: float = 0.0
    """G_w − opening: how much further apart the stripes' centres are than the jaws' faces."""
    jaw_depth_error: float = 0.0
    """How far the jaws reach below P."""
    exact: bool = False
    """True: each error is exactly its value (+), the same in every trial, not drawn."""

    def __post_init__(self) -> None:
        for name in ("stripe_length_error", "stripe_spacing_error", "jaw_depth_error"):
            if not 0.0 <= getattr(self, name) < 0.5:
                raise ValueError(f"{name} must be in [0, 0.5) (a relative ± error)")


@dataclass(frozen=True)
class ProtocolConfig:
    """The paper's protocol (docs/rig.md, "The experiment")."""

    delta_ranges_deg: list[Span] = field(default_factory=lambda: [(0, 5), (13, 17), (23, 27)])
    """Ranges of the inclination δ, set by where the stand stands."""
    d_x_mm: float = 40.0
    tolerance_mm: float = 1.0
    gains: tuple[float, float, float] = (0.6, 0.6, 0.6)
    """K_x, K_y, K_z of eq 8 for the paper's method and the Broyden baseline."""
    gains_ours: tuple[float, float, float] = (0.9, 0.9, 0.9)
    """The same for lsq, adaptive and the oracle, whose estimates are accurate to a few per
    cent: a near-deadbeat gain is stable for them and saves repetitions."""
    max_repetitions: int = 30
    disturb_at_repetition: int = 1
    """Disturbance runs: applied as this repetition's move goes out, so the next look sees
    the changed rig (1: after the first look; our methods need about 3.5 repetitions, so
    later ones would often fall in the blind ballistic grasp instead of the approach)."""


@dataclass(frozen=True)
class Scenario:
    ranges: Ranges = field(default_factory=Ranges)
    model: ModelErrors = field(default_factory=ModelErrors)
    protocol: ProtocolConfig = field(default_factory=ProtocolConfig)


def load_scenario(path: str | os.PathLike[str]) -> Scenario:
    """A scenario file over the defaults; ConfigError naming the file and the key."""
    return load(Scenario, path)


@dataclass(frozen=True)
class TrialSpec:
    """One trial's unknowns, drawn from a seed; every method runs the same ones."""

    index: int
    seed: int
    delta_range: Span
    delta_deg: float
    head: HeadParams
    stand_axes_mm: tuple[float, float, float]
    ptu_zero_rad: tuple[float, float, float, float]
    object_base_mm: tuple[float, float, float]
    kin_error_scale: float
    gripper_start_mm: tuple[float, float, float]
    aim_error_deg: float
    gripper: GripperGeometry = field(default_factory=GripperGeometry)
    """The jaws as built (the controller is told the nominal ones)."""

    def scene_object(self) -> SceneObject:
        return SceneObject(position=np.array(self.object_base_mm, float))


def _u(rng: np.random.Generator, span: Span) -> float:
    return float(rng.uniform(span[0], span[1]))


def _pm(rng: np.random.Generator, half: float) -> float:
    return float(rng.uniform(-half, half))


SCENARIO_TAG = 0x5CE7A210
"""The scenario's own draws come from ``SeedSequence([SCENARIO_TAG, seed])``, a stream
apart from ``default_rng(seed)`` here and from the rig's (``server.sim.task``): a key
added to a scenario leaves every other draw of the trial where it was."""
SCENARIO_COMPONENTS = ("model",)
"""One child stream each, in this order (append only)."""


def scenario_rngs(seed: int) -> dict[str, np.random.Generator]:
    children = np.random.SeedSequence([SCENARIO_TAG, seed]).spawn(len(SCENARIO_COMPONENTS))
    return {k: np.random.default_rng(c) for k, c in zip(SCENARIO_COMPONENTS, children, strict=True)}


def true_gripper(m: ModelErrors, rng: np.random.Generator) -> GripperGeometry:
    nominal = GripperGeometry()
    if not (m.stripe_length_error or m.stripe_spacing_error or m.jaw_depth_error):
        return nominal
    e = (np.ones(3) if m.exact else rng.uniform(-1.0, 1.0, 3)) * (
        m.stripe_length_error,
        m.stripe_spacing_error,
        m.jaw_depth_error,
    )
    return nominal.off_nominal(float(e[0]), float(e[1]), float(e[2]))


def sample_trial(
    index: int, seed: int, delta_range: Span, r: Ranges, model: ModelErrors | None = None
) -> TrialSpec:
    rng = np.random.default_rng(seed)
    draws = scenario_rngs(seed)

    def intrinsics() -> Intrinsics:
        return Intrinsics(
            fx=_u(rng, r.fx_px),
            aspect=_u(rng, r.aspect),
            cx=384 + _pm(rng, r.principal_offset_px),
            cy=288 + _pm(rng, r.principal_offset_px),
            k1=_u(rng, r.k1),
            k2=_u(rng, r.k2),
        )

    def mounting() -> Mounting:
        lat = r.centre_offset_lateral_mm
        offset = (_pm(rng, lat), _pm(rng, lat), _u(rng, r.centre_offset_axial_mm))
        return Mounting(offset, math.radians(_pm(rng, r.roll_deg)))

    obj = (_u(rng, r.object_x_mm), _u(rng, r.object_y_mm), _u(rng, r.object_z_mm))
    axes = (_u(rng, r.carriage_mm), _u(rng, r.carriage_mm), _u(rng, r.stand_height_mm))
    stand0 = StandPlacement()
    delta = _u(rng, delta_range)
    # The stand stands beyond the object (far side, cameras tilted back toward the base) by
    # as much as makes the plane Σ through the baseline and the object incline by δ.
    height = stand0.base_height_mm + axes[2] - (obj[2] + 5.0)
    stand = StandPlacement(
        x_mm=obj[0] + height * math.tan(math.radians(delta)),
        y_mm=_pm(rng, r.stand_y_mm),
        yaw_rad=math.radians(_pm(rng, r.stand_yaw_deg)),
    )
    head = HeadParams(stand, mounting(), mounting(), intrinsics(), intrinsics())
    zero = tuple(math.radians(_pm(rng, r.ptu_zero_deg)) for _ in range(4))
    u = np.array(obj[:2]) / np.hypot(*obj[:2])
    geom = ArmGeometry()
    for _ in range(100):  # a start pose the arm can take (the operator would not pick another)
        radial = _u(rng, r.start_radial_mm)
        lateral = _pm(rng, r.start_lateral_mm)
        start = (
            obj[0] - radial * u[0] - lateral * u[1],
            obj[1] - radial * u[1] + lateral * u[0],
            obj[2] + 5.0 + _u(rng, r.start_height_mm),
        )
        if in_workspace(geom, (*start, 0.0, 0.0))[0]:
            break
    return TrialSpec(
        index=index,
        seed=seed,
        delta_range=delta_range,
        delta_deg=delta,
        head=head,
        stand_axes_mm=axes,
        ptu_zero_rad=(zero[0], zero[1], zero[2], zero[3]),
        object_base_mm=obj,
        kin_error_scale=_u(rng, r.kin_error_scale),
        gripper_start_mm=start,
        aim_error_deg=r.aim_error_deg,
        gripper=true_gripper(model or ModelErrors(), draws["model"]),
    )


def trials(scenario: Scenario, per_range: int, seed: int) -> list[TrialSpec]:
    out = []
    for k, dr in enumerate(scenario.protocol.delta_ranges_deg):
        for i in range(per_range):
            span = (float(dr[0]), float(dr[1]))
            s = seed * 1_000_003 + k * 10_007 + i
            out.append(sample_trial(i, s, span, scenario.ranges, scenario.model))
    return out
