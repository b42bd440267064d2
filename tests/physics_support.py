"""A gripper and an object in the MuJoCo world, the arm driven by its emulator's own bytes."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from server.control.grasp import GraspParams, ballistic_plan
from server.sim.clock import SimClock
from server.sim.emulators.movemaster import MovemasterEmulator
from server.sim.physics import MujocoBackend
from server.sim.rig import SimRig
from server.sim.scene import SceneObject, gripper_rotation

CYLINDER = SceneObject(position=np.zeros(3))  # the paper's: 15 mm across, 10 mm high
NOMINAL_O = np.array([300.0, 0.0, 45.0])
"""The object's centre of gravity the plan aims at (a 10 mm cylinder on a 40 mm post)."""


def mp(p: np.ndarray) -> str:
    return f"MP {p[0]:.1f},{p[1]:.1f},{p[2]:.1f},0,0"


def ballistic_commands(o: np.ndarray = NOMINAL_O, size_mm: float = 15.0) -> list[str]:
    """The controller's blind grasp (over, down, open, close, lift) from the end of its
    approach, P at D_x before O, as ``GraspLoop._ballistic`` sends it."""
    p = GraspParams()
    u = np.array([o[0], o[1], 0.0]) / math.hypot(o[0], o[1])
    start = o - p.d_x_mm * u
    plan = ballistic_plan(start, o - start, size_mm, p)
    return [
        "NT",
        mp(start + np.array([0.0, 0.0, 60.0])),
        mp(start),
        *([mp(plan.rise)] if plan.rise is not None else []),
        mp(plan.above),
        f"GW {p.jaw_open_mm:.1f}",
        mp(plan.grasp),
        f"GW {plan.opening_mm:.1f}",
        "GC",
        mp(plan.lift),
    ]


class Scene:
    """A MuJoCo world and the arm's emulator at time scale 0: a rig's (with its cameras),
    or on their own (no ptys, no cameras)."""

    def __init__(self, rig: SimRig | None = None) -> None:
        if rig is not None:
            self.backend, self.arm = rig.backend, rig.arm
            return
        self.backend = MujocoBackend(SimClock(0.0))
        # No kinematic errors: the jaws go where they are sent, to within an encoder count.
        self.arm = MovemasterEmulator(self.backend, 0, kin_error_scale=0.0)

    async def send(self, *commands: str) -> None:
        for c in commands:
            await self.arm.handle(c.encode() + b"\r")
            assert self.arm.error_state == 0, f"{c}: {self.arm.error_reason}"

    def place(self, base_mm: np.ndarray, obj: SceneObject = CYLINDER) -> None:
        self.backend.place(replace(obj, position=np.asarray(base_mm, float)))

    def status(self) -> str:
        return self.backend.object_status(0).state

    def base(self) -> np.ndarray:
        return self.backend.object_pose(0).base_mm


async def grasp_pose(commands: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Where the jaws truly are when the sequence reaches the grasp (P, the gripper frame),
    from a dry run with nothing on the table (the same bytes give the same joints)."""
    dry = Scene()
    await dry.send(*commands[: commands.index("GC") - 1])  # to the bottom of the descent
    pose = dry.arm.gripper_pose()
    return pose.position.copy(), gripper_rotation(pose.yaw, pose.pitch, pose.roll)


async def ballistic_outcome(
    offset_mm: tuple[float, float, float],
    commands: list[str],
    grasp: tuple[np.ndarray, np.ndarray],
    scene: Scene | None = None,
) -> tuple[str, Scene, float]:
    """Run the blind grasp with the cylinder (and its post) off where the plan aims by
    ``offset_mm`` (along the jaws, across them, up) from where the jaws really are, and say
    what became of it: held, slipped (held when the jaws closed, not after the lift),
    knocked (toppled or fallen), pushed (moved on its post), missed (untouched or unmoved);
    and how far the descent (before the jaws close in to the grasp opening) moved it (mm)."""
    p, rot = grasp
    along, across, up = offset_mm
    # The plan puts P 6 mm above O, O 5 mm above the base: the nominal base is 11 mm below P.
    base = p - [0.0, 0.0, 11.0] + rot @ np.array([along, across, 0.0]) + [0.0, 0.0, up]
    scene = scene or Scene()
    scene.place(base)
    rest = scene.base().copy()
    close = commands.index("GC")
    await scene.send(*commands[: close - 1])  # to the bottom of the descent
    descent = float(np.linalg.norm(scene.base() - rest))
    await scene.send(*commands[close - 1 : close + 1])
    held_at_close = scene.status() == "held"
    await scene.send(*commands[close + 1 :])
    state = scene.status()
    if state == "held" and scene.base()[2] > base[2] + 10.0:
        outcome = "held"
    elif held_at_close:
        outcome = "slipped"
    elif state in ("toppled", "fallen"):
        outcome = "knocked"
    elif state == "pushed":
        outcome = "pushed"
    else:
        outcome = "missed"
    return outcome, scene, descent


def rig() -> SimRig:
    """A rig with cameras on MuJoCo, its arm without kinematic errors, at time scale 0."""
    r = SimRig(seed=0, time_scale=0.0, kin_error_scale=0.0, aim_error_deg=0.0, physics="mujoco")
    r.initialize()  # the heads pointed at the object
    return r
