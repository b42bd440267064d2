"""What a trial does to the world besides the controller: seeds and disturbances.

One ``np.random.Generator`` per component, each spawned from the trial's seed by
``np.random.SeedSequence`` (independent streams, no ``seed + k`` arithmetic), and the
disturbances an experiment applies in the middle of an approach, as typed values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from server.sim.truth import Truth

COMPONENTS = (
    "ptu_left",
    "ptu_right",
    "stand",
    "arm",
    "aim",
    "camera_left",
    "camera_right",
    "disturbance",
    "world",
    "arm_play",
)
"""Components that draw random numbers; the order fixes each one's stream (append only)."""

DISTURBANCES = (
    "stand_moved",
    "stand_height",
    "baseline",
    "ptu_bumped",
    "object_moved",
    "ptu_bumped_6deg",
)


def component_seeds(seed: int) -> dict[str, np.random.SeedSequence]:
    children = np.random.SeedSequence(seed).spawn(len(COMPONENTS))
    return dict(zip(COMPONENTS, children, strict=True))


@dataclass(frozen=True)
class MoveStand:
    """Move the whole stand on the table (None: that coordinate stays)."""

    x_mm: float | None = None
    y_mm: float | None = None
    yaw_deg: float | None = None
    base_height_mm: float | None = None


@dataclass(frozen=True)
class DisplaceCarriage:
    """Push one ISEL carriage by hand (0 left, 1 right, 2 height); its counter keeps its value."""

    axis: int
    mm: float


@dataclass(frozen=True)
class BumpPtu:
    """Knock a head: its true angles shift, the unit does not notice."""

    side: str
    pan_deg: float
    tilt_deg: float


@dataclass(frozen=True)
class MoveObject:
    """Put the object to grasp somewhere else (base centre, mm)."""

    x: float
    y: float
    z: float


Disturbance = MoveStand | DisplaceCarriage | BumpPtu | MoveObject


def draw(kind: str, truth: Truth, rng: np.random.Generator) -> Disturbance:
    """One disturbance of the named kind, drawn from where the rig is now."""
    sign = float(rng.choice([-1.0, 1.0]))
    st = truth.stand
    if kind == "stand_moved":
        return MoveStand(x_mm=st.x_mm + sign * 30.0, y_mm=st.y_mm + rng.uniform(-30, 30))
    if kind == "stand_height":
        return MoveStand(base_height_mm=st.base_height_mm + sign * 40.0)
    if kind == "baseline":
        axis = int(rng.integers(0, 2))
        return DisplaceCarriage(axis, float(np.clip(st.axes_mm[axis] + sign * 40.0, 0.0, 315.0)))
    if kind == "ptu_bumped":
        side = "left" if rng.random() < 0.5 else "right"
        return BumpPtu(side, sign * 3.0, float(rng.choice([-1.0, 1.0])) * 2.0)
    if kind == "ptu_bumped_6deg":  # a harder knock: 6° in a random direction of pan and tilt
        side = "left" if rng.random() < 0.5 else "right"
        a = rng.uniform(0, 2 * math.pi)
        return BumpPtu(side, 6.0 * math.cos(a), 6.0 * math.sin(a))
    if kind == "object_moved":
        assert truth.target is not None
        x, y, z = truth.target.base_mm
        a = rng.uniform(0, 2 * math.pi)
        return MoveObject(x + 15 * math.cos(a), y + 15 * math.sin(a), z)
    raise ValueError(f"unknown disturbance {kind!r}; expected one of {DISTURBANCES}")
