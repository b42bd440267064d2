"""Configuration of an SO-101 arm on a Feetech STS bus."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from server.devices.arm.kinematics import Workspace
from server.devices.arm.so101.kinematics import So101Geometry
from server.devices.feetech.config import DEFAULT_BAUDRATE, FeetechBusConfig
from server.devices.serial_line import SerialConfig

JOINTS = ("shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "gripper")


def _workspace() -> Workspace:
    # Round what the nominal model reaches with the gripper level (pitch 0; the wrist's ±95°
    # leaves only radii beyond about 270 mm near the table), in the nominal frame. With the
    # encoder zeros unknown (±5°) that frame puts P up to some 60 mm above or below where it
    # truly is (docs/so101.md), so the floor is the model's reach, not the table: the table
    # is kept by the grasp aiming at the object it sees. Set z_min_mm for your arm (jog the
    # jaws down to the table, read z, add 20) to make it a table guard.
    return Workspace(z_min_mm=-30.0, z_max_mm=260.0, r_min_mm=150.0, r_max_mm=430.0,
                     yaw_max_deg=100.0)  # fmt: skip


@dataclass(frozen=True)
class So101Config:
    type: str = "so101"
    PORT_KEY: ClassVar[str] = "bus"
    """The ports-file key of its line: a simulated rig's one bus carries every servo."""
    serial: SerialConfig = field(
        default_factory=lambda: SerialConfig(baudrate=DEFAULT_BAUDRATE, timeout_s=0.1)
    )
    """The bus adapter's port (``/dev/serial/by-id/...``) at 1 Mbaud; ``timeout_s`` per
    transaction. Heads on the same port share the bus (``feetech.shared``)."""
    retries: int = 2
    """Extra attempts for reads and pings (never for writes)."""
    ids: tuple[int, ...] = (1, 2, 3, 4, 5, 6)
    """Servo ids of shoulder pan, shoulder lift, elbow flex, wrist flex, wrist roll, gripper."""
    zero_raw: tuple[int, ...] = (2048, 2048, 2048, 2048, 2048, 2048)
    """Nominal counts at the URDF's zero pose (LeRobot's calibration puts the middle of each
    range at 2048). Not measured: each real zero is off by some degrees, which the
    uncalibrated method tolerates."""
    direction: tuple[int, ...] = (1, 1, 1, 1, 1, 1)
    """+1 if counts grow with the URDF's angle, -1 if the horn is mounted the other way."""
    speed_steps_s: int = 1200
    """``goal_speed`` of the joint that moves farthest; the others are slowed to arrive at
    the same time (0.088° a step: 1200 is about 105°/s)."""
    acceleration: int = 40
    """``acceleration`` register (100 steps/s² a unit)."""
    gripper_speed_steps_s: int = 1500
    move_timeout_s: float = 15.0
    """Longest a move may take before it counts as lost."""
    arrival_tolerance_steps: int = 25
    """How far a joint may end from its goal (a loaded servo sags a few counts)."""
    poll_interval_s: float = 0.2
    geometry: So101Geometry = field(default_factory=So101Geometry)
    workspace: Workspace = field(default_factory=_workspace)
    fiducial_frame_mm: float = 32.0
    """What ``jaw_mm`` tells the controller: the stripes' spacing less a stripe's width (the
    paper's G_w less the width). Fixed by the fiducial plate, whatever the opening."""
    fixed_jaw_mm: float = 16.0
    """The fixed jaw's inner face, this far to the gripper's right of P (the plate puts P
    over the gap's centre at a 32 mm opening): the grasp sets the object down beside it
    and the moving jaw closes it on (docs/so101.md)."""

    def __post_init__(self) -> None:
        for name in ("ids", "zero_raw", "direction"):
            if len(getattr(self, name)) != len(JOINTS):
                raise ValueError(f"{name} needs {len(JOINTS)} values ({', '.join(JOINTS)})")
        if len(set(self.ids)) != len(self.ids) or not all(0 <= i <= 253 for i in self.ids):
            raise ValueError(f"ids must be distinct servo ids 0..253, got {list(self.ids)}")
        if any(d not in (1, -1) for d in self.direction):
            raise ValueError(f"direction values must be 1 or -1, got {list(self.direction)}")
        if any(not 0 <= z <= 4095 for z in self.zero_raw):
            raise ValueError(f"zero_raw values must be 0..4095, got {list(self.zero_raw)}")
        if not 0 < self.speed_steps_s < 32768 or not 0 < self.gripper_speed_steps_s < 32768:
            raise ValueError("speeds must be 1..32767 steps/s")
        if not 0 <= self.acceleration <= 254:
            raise ValueError(f"acceleration must be 0..254, got {self.acceleration}")
        if self.move_timeout_s <= 0 or self.poll_interval_s <= 0 or self.retries < 0:
            raise ValueError("timeouts and the poll interval must be > 0, retries >= 0")
        if self.fiducial_frame_mm <= 0:
            raise ValueError("fiducial_frame_mm must be > 0")
        if self.fixed_jaw_mm <= 0:
            raise ValueError("fixed_jaw_mm must be > 0")

    def bus(self) -> FeetechBusConfig:
        s = self.serial
        return FeetechBusConfig(s.port, s.baudrate, s.timeout_s, self.retries)
