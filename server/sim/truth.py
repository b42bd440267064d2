"""The simulated world as it really is, typed: what the scorer, the 3-D view and the API read.

Only the experimenter's side reads it (``server.experiments``, ``server.viz``, the sim
endpoints); the controller never does. ``as_dict`` is its JSON form (``GET /truth``).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

Vec3 = tuple[float, float, float]
Mat3 = tuple[Vec3, Vec3, Vec3]


@dataclass(frozen=True)
class GripperTruth:
    position_mm: Vec3
    """The true P: centre of the stripes' square."""
    yaw_rad: float
    pitch_rad: float
    roll_rad: float
    opening_mm: float
    """The jaws' true gap."""


@dataclass(frozen=True)
class ContactTruth:
    """The contact that last changed an object's state."""

    time_s: float
    """Device time of the contact."""
    a: str
    b: str
    position_mm: Vec3
    force_n: float


@dataclass(frozen=True)
class ObjectTruth:
    index: int
    """0 is the object to grasp; the rest are distractors."""
    shape: str
    base_mm: Vec3
    """Centre of the object's base face."""
    centroid_mm: Vec3
    """Its centre of gravity (the paper's O)."""
    rotation: Mat3
    """The object's frame in R (rows of the matrix); its z axis is the object's axis."""
    state: str
    """``resting``, ``pushed``, ``toppled``, ``held`` or ``fallen``."""
    contact: ContactTruth | None
    """The contact that changed the state (None: untouched)."""

    @property
    def held(self) -> bool:
        return self.state == "held"


@dataclass(frozen=True)
class Intrinsics:
    fx: float
    fy: float
    cx: float
    cy: float
    k1: float


@dataclass(frozen=True)
class CameraTruth:
    centre_mm: Vec3
    rotation: Mat3
    """World-from-camera rotation (rows); its columns are the camera's axes in R."""
    optical_axis: Vec3
    intrinsics: Intrinsics


@dataclass(frozen=True)
class StandTruth:
    x_mm: float
    """The stand's origin in R: the baseline's midpoint at the vertical axis' zero."""
    y_mm: float
    yaw_rad: float
    base_height_mm: float
    axes_mm: Vec3
    """The ISEL carriages' true positions (left, right, height)."""


@dataclass(frozen=True)
class Truth:
    gripper: GripperTruth
    objects: tuple[ObjectTruth, ...]
    cameras: dict[str, CameraTruth]
    stand: StandTruth
    ptu: dict[str, tuple[float, float]]
    """True (pan, tilt) of each head, rad."""

    @property
    def target(self) -> ObjectTruth | None:
        """The object to grasp."""
        return self.objects[0] if self.objects else None

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        t = self.target
        # "object": the object to grasp, as the API has always named it.
        none = {"centroid_mm": None, "base_mm": None, "shape": None, "held": False}
        out["object"] = none if t is None else asdict(t) | {"held": t.held}
        out["ptu"] = {side: list(a) for side, a in self.ptu.items()}
        return out
