"""What a trial randomises (everything the controller does not know) and the protocol.

A scenario file (TOML, ``load_scenario``) overrides any of it: ``[ranges]`` and
``[protocol]`` tables with the field names below, converted as strictly as the daemon's
config (``server.tables``): unknown keys are refused, naming the key and the file.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from server.devices.arm.kinematics import ArmGeometry, in_workspace
from server.sim.camera_model import Intrinsics
from server.sim.head import HeadParams, Mounting, StandPlacement
from server.sim.scene import SceneObject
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
class ProtocolConfig:
    """The paper's protocol (docs/rig.md, "The experiment")."""

    delta_ranges_deg: list[Span] = field(default_factory=lambda: [(0, 5), (13, 17), (23, 27)])
    """Ranges of the inclination δ, set by where the stand stands."""
    d_x_mm: float = 40.0
    tolerance_mm: float = 1.0
    max_repetitions: int = 30
    disturb_at_repetition: int = 1
    """Disturbance runs: applied as this repetition's move goes out, so the next look sees
    the changed rig (1: after the first look; our methods need about 3.5 repetitions, so
    later ones would often fall in the blind ballistic grasp instead of the approach)."""


@dataclass(frozen=True)
class Scenario:
    ranges: Ranges = field(default_factory=Ranges)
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

    def scene_object(self) -> SceneObject:
        return SceneObject(position=np.array(self.object_base_mm, float))


def _u(rng: np.random.Generator, span: Span) -> float:
    return float(rng.uniform(span[0], span[1]))


def _pm(rng: np.random.Generator, half: float) -> float:
    return float(rng.uniform(-half, half))


def sample_trial(index: int, seed: int, delta_range: Span, r: Ranges) -> TrialSpec:
    rng = np.random.default_rng(seed)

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
    )


Stream = Literal["evaluation", "tuning"]

STREAM_BASE: dict[str, int] = {"evaluation": 0, "tuning": 1 << 62}
"""Where each stream's trial seeds start. A trial is a function of its one integer seed (its
unknowns here, its world's components through ``SeedSequence``), so two streams whose seeds
lie in disjoint intervals share no trial: every evaluation seed is below ``SEED_SPAN``
(< 2⁵²), far below the first tuning seed (2⁶²). No table1 or disturbance trial, for any
--seed, can be a trial a gain was tuned on."""
MAX_SEED = (1 << 32) - 1
"""The largest --seed."""
MAX_PER_RANGE = 10_007
"""Trials per δ range: index i < 10_007 keeps the ranges' seeds apart."""
MAX_RANGES = 99
"""δ ranges: k · 10_007 + i < 1_000_003 keeps one --seed's trials apart from the next's."""
SEED_SPAN = (MAX_SEED + 1) * 1_000_003
"""Every seed of a stream lies in [base, base + SEED_SPAN)."""


def trial_seed(stream: Stream, seed: int, k: int, i: int) -> int:
    """The seed of trial ``i`` of δ range ``k`` under --seed ``seed`` in ``stream``
    (one-to-one within the limits above, which it refuses to leave)."""
    if not 0 <= seed <= MAX_SEED:
        raise ValueError(f"seed must be in 0..{MAX_SEED}, not {seed}")
    if not (0 <= k < MAX_RANGES and 0 <= i < MAX_PER_RANGE):
        raise ValueError(f"at most {MAX_RANGES} δ ranges of {MAX_PER_RANGE} trials each")
    return STREAM_BASE[stream] + seed * 1_000_003 + k * 10_007 + i


def trials(
    scenario: Scenario, per_range: int, seed: int, stream: Stream = "evaluation"
) -> list[TrialSpec]:
    """``per_range`` trials per δ range; ``stream`` "tuning" for the gain sweep alone."""
    out = []
    for k, dr in enumerate(scenario.protocol.delta_ranges_deg):
        for i in range(per_range):
            span = (float(dr[0]), float(dr[1]))
            out.append(sample_trial(i, trial_seed(stream, seed, k, i), span, scenario.ranges))
    return out
