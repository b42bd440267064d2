"""The scenario's tables beyond ``[ranges]``: how a trial starts, what stands on the table,
the imaging, the arm's play and the model's errors, and how each is drawn.

Each table is a frozen dataclass (its keys are its fields, documented in
``scenarios/README.md``); each ``draw_*`` takes the generator of its own stream
(``scenario.scenario_rngs``), so that a key changes its own draws and no other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from server.devices.arm.kinematics import ArmGeometry, fk, ik, in_workspace
from server.sim.render import ImagingParams
from server.sim.scene import GripperGeometry, SceneObject

Span = tuple[float, float]
SHAPES = ("cylinder", "box")
OBJECT_HEIGHT_MM = 10.0
HOME_MM = (250.0, 0.0, 200.0)
"""Where the arm rests at power-up (the emulator's home): a start is reached from there."""


def _span(name: str, s: Span, lo: float, hi: float) -> None:
    if not lo <= s[0] <= s[1] <= hi:
        raise ValueError(f"{name} must be [min, max] with {lo} <= min <= max <= {hi}")


@dataclass(frozen=True)
class StartConfig:
    aimed: bool = True
    """true: the operator aimed the heads at the object (within ``[ranges] aim_error_deg``);
    false: each head's pan and tilt start within ± ``head_offset_deg`` of pointing at it,
    the object often out of view: the daemon must find it."""
    gripper: Literal["near", "anywhere"] = "near"
    """near: placed before the object from its true position (``[ranges] start_*``);
    anywhere: a random pose in the workspace clear of every object, in view or not."""
    head_offset_deg: float = 15.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.head_offset_deg <= 40.0:
            raise ValueError("head_offset_deg must be in [0, 40]")


@dataclass(frozen=True)
class SceneConfig:
    distractors: tuple[int, int] = (0, 0)
    """How many other objects stand on the table, [min, max] (drawn per trial)."""
    shapes: tuple[str, ...] = ("cylinder",)
    """The object's shape, drawn from these."""
    object_diameter_mm: Span = (15.0, 15.0)
    """A cylinder's diameter or a box's side (the paper's cylinder: 15 mm)."""

    def __post_init__(self) -> None:
        lo, hi = self.distractors
        if not 0 <= lo <= hi <= 12:
            raise ValueError("distractors must be [min, max] with 0 <= min <= max <= 12")
        bad = [s for s in self.shapes if s not in SHAPES]
        if bad or not self.shapes:
            raise ValueError(f"shapes must be a non-empty list of {', '.join(SHAPES)}")
        _span("object_diameter_mm", self.object_diameter_mm, 8.0, 24.0)


@dataclass(frozen=True)
class ImagingConfig:
    light: Span = (1.0, 1.0)
    """Overall gain of the lamps."""
    gradient: Span | None = None
    """Strength of the lamp's gradient across the image (relative, in a random direction);
    unset: the fixed gradient (0.12, −0.08) of the default rig."""
    noise_sigma: Span = (2.5, 2.5)
    """Sensor noise, grey levels."""
    blur_px: Span = (0.7, 0.7)
    """Gaussian blur (σ, px) of the optics."""

    def __post_init__(self) -> None:
        _span("light", self.light, 0.3, 2.0)
        if self.gradient is not None:
            _span("gradient", self.gradient, 0.0, 0.5)
        _span("noise_sigma", self.noise_sigma, 0.0, 20.0)
        _span("blur_px", self.blur_px, 0.0, 3.0)


@dataclass(frozen=True)
class ArmConfig:
    repeatability_mm: float = 0.0
    """± per move: P lands within this of where the counts say (Movemaster EX: 0.3 mm)."""
    backlash_deg: float = 0.0
    """Each joint's play: its output lags the encoder by half this against its motion."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.repeatability_mm <= 5.0:
            raise ValueError("repeatability_mm must be in [0, 5]")
        if not 0.0 <= self.backlash_deg <= 1.0:
            raise ValueError("backlash_deg must be in [0, 1]")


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
class Distractor:
    """One other object on the table (plain numbers: a trial's spec compares and pickles)."""

    x_mm: float
    y_mm: float
    shape: str
    size_mm: float
    """Diameter or side."""
    height_mm: float
    yaw_rad: float
    brightness: float
    """Times the object's grey levels: about 1 bright, 0.1-0.3 darker than the contrast
    the segmentation needs over the table."""

    def scene_object(self) -> SceneObject:
        return SceneObject(
            position=np.array([self.x_mm, self.y_mm, 0.0]),
            shape=self.shape,
            diameter_mm=self.size_mm,
            height_mm=self.height_mm,
            size_mm=(self.size_mm, self.size_mm, self.height_mm),
            yaw_rad=self.yaw_rad,
            brightness=self.brightness,
        )


def true_gripper(m: ModelErrors, rng: np.random.Generator) -> GripperGeometry:
    nominal = GripperGeometry()
    if not (m.stripe_length_error or m.stripe_spacing_error or m.jaw_depth_error):
        return nominal
    errors = (m.stripe_length_error, m.stripe_spacing_error, m.jaw_depth_error)
    e = (np.ones(3) if m.exact else rng.uniform(-1.0, 1.0, 3)) * errors
    return nominal.off_nominal(float(e[0]), float(e[1]), float(e[2]))


def draw_object(sc: SceneConfig, rng: np.random.Generator) -> tuple[str, float, float]:
    """The object's shape, diameter (or side) and yaw."""
    shape = str(rng.choice(list(sc.shapes)))
    d = float(rng.uniform(*sc.object_diameter_mm))
    return shape, d, float(rng.uniform(0.0, math.pi / 2)) if shape == "box" else 0.0


def _in_corridor(xy: np.ndarray, obj: np.ndarray, half: float) -> bool:
    """Within ``half`` of the segment from the base to just beyond the object: where the
    arm approaches it (the gripper points radially, D_x before it)."""
    r = float(np.hypot(*obj))
    u = obj / r
    along = float(xy @ u)
    lateral = abs(float(xy[0] * -u[1] + xy[1] * u[0]))
    return along < r + 15.0 and lateral < half


def draw_distractors(
    sc: SceneConfig, rng: np.random.Generator, obj_xy: np.ndarray, obj_half: float
) -> tuple[Distractor, ...]:
    """Bright distractors larger than the object (the paper's rule picks the smallest bright
    blob: docs on telling them apart in scenarios/README.md) and dark ones of any size;
    the first half 20-45 mm from the object edge to edge (beside or beyond it, not in the
    arm's way),
    the rest anywhere on the table in front of the arm. Never in the approach corridor."""
    n = int(rng.integers(sc.distractors[0], sc.distractors[1] + 1))
    placed: list[tuple[np.ndarray, float]] = [(obj_xy, obj_half + 4.0)]  # + the post's clearance
    out: list[Distractor] = []
    away = math.atan2(obj_xy[1], obj_xy[0])
    for k in range(n):
        bright = bool(rng.random() < 0.5)
        size = float(rng.uniform(1.6, 2.6) * 2 * obj_half if bright else rng.uniform(12.0, 40.0))
        shape = str(rng.choice(list(SHAPES)))
        half = size / 2 if shape == "cylinder" else size / math.sqrt(2)
        for _ in range(200):
            if k < (n + 1) // 2:
                a = away + float(rng.uniform(-1.9, 1.9))  # not toward the base
                gap = float(rng.uniform(20.0, 45.0))  # edge to edge: the jaws' tips need 17
                xy = obj_xy + (obj_half + half + gap) * np.array([math.cos(a), math.sin(a)])
            else:
                r, a = float(rng.uniform(180.0, 420.0)), float(rng.uniform(-0.9, 0.9))
                xy = r * np.array([math.cos(a), math.sin(a)])
            clear = all(np.hypot(*(xy - c)) > half + h + 15.0 for c, h in placed)
            if clear and not _in_corridor(xy, obj_xy, half + 35.0):
                break
        else:
            continue  # no room: fewer distractors (drawn, so the stream stays aligned)
        placed.append((xy, half))
        out.append(
            Distractor(
                x_mm=float(xy[0]),
                y_mm=float(xy[1]),
                shape=shape,
                size_mm=size,
                height_mm=float(rng.uniform(8.0, 25.0)),
                yaw_rad=float(rng.uniform(0.0, math.pi / 2)),
                brightness=float(rng.uniform(0.85, 1.05) if bright else rng.uniform(0.1, 0.3)),
            )
        )
    return tuple(out)


def _clear_of(p: np.ndarray, tops: list[tuple[np.ndarray, float, float]]) -> bool:
    """P (and the jaws 20 mm below it) clear of every object (xy, half-width, top height)."""
    return all(
        np.hypot(*(p[:2] - xy)) > half + 45.0 or p[2] - 20.0 > top + 10.0 for xy, half, top in tops
    )


def draw_start_anywhere(
    rng: np.random.Generator, tops: list[tuple[np.ndarray, float, float]]
) -> tuple[float, float, float] | None:
    """A pose the arm can take anywhere in front of it, reached from home without passing
    through any object (checked along the joint-interpolated path); None: none found."""
    geom = ArmGeometry()
    home = ik(geom, *HOME_MM, 0.0, 0.0)
    assert home is not None
    for _ in range(200):
        r, a = float(rng.uniform(160.0, 420.0)), float(rng.uniform(-0.9, 0.9))
        p = np.array([r * math.cos(a), r * math.sin(a), float(rng.uniform(45.0, 300.0))])
        if not in_workspace(geom, (*p, 0.0, 0.0))[0] or not _clear_of(p, tops):
            continue
        q = ik(geom, float(p[0]), float(p[1]), float(p[2]))
        if q is None:
            continue
        path = (fk(geom, home + s * (q - home))[:3] for s in np.linspace(0.0, 1.0, 25))
        if all(_clear_of(x, tops) for x in path):
            return (float(p[0]), float(p[1]), float(p[2]))
    return None


def draw_imaging(c: ImagingConfig, rng: np.random.Generator) -> ImagingParams:
    default = ImagingParams()
    gradient = default.gradient
    if c.gradient is not None:
        g, a = float(rng.uniform(*c.gradient)), float(rng.uniform(0.0, 2 * math.pi))
        gradient = (g * math.cos(a), g * math.sin(a))
    return ImagingParams(
        noise_sigma=float(rng.uniform(*c.noise_sigma)),
        blur_sigma=float(rng.uniform(*c.blur_px)),
        vignetting=default.vignetting,
        gradient=gradient,
        light=float(rng.uniform(*c.light)),
    )
