"""The bench's frames: real stereo pairs of the simulated rig.

Each scene is one of the experiment's randomised trials (heads, lenses, stand, object), built
as a ``SimRig`` at device time 0, with a distractor box beyond the object and the gripper
posed part of the way from its start toward the object, so that both cameras see the jaws'
stripes, the object and the distractor. The arm is posed through its emulator's own command
handler (``NT``, ``MP``, ``GW``), the heads aimed as the operator aims them, and the frames
come from ``SimRig.render``: the renderer, light, blur and noise every trial sees.
"""

from __future__ import annotations

import asyncio
import dataclasses
import hashlib
from dataclasses import dataclass

import numpy as np

from server.devices.camera.frame import CCIR_SIZE
from server.experiments.scenario import Scenario, TrialSpec, trials
from server.experiments.trial import make_rig
from server.sim.render import Renderer
from server.sim.rig import SimRig

SIZE = CCIR_SIZE
SIZES = ((SIZE[0] // 2, SIZE[1] // 2), SIZE, (SIZE[0] * 2, SIZE[1] * 2))
"""Image sizes of the growth measurement (half, the cameras' own, double)."""

Pair = tuple[np.ndarray, np.ndarray]


@dataclass
class Scene:
    spec: TrialSpec
    rig: SimRig
    gripper_mm: np.ndarray
    """Where the gripper point was commanded (robot frame, mm)."""

    def pair(self) -> Pair:
        left, _ = self.rig.render("left")
        right, _ = self.rig.render("right")
        return left, right

    def pair_at_size(self, width: int, height: int, renderers: dict[str, Renderer]) -> Pair:
        """The same view rendered at another size: the intrinsics scaled with the image."""
        out = []
        for side in ("left", "right"):
            cam = self.rig.world.camera(side)
            k = cam.intrinsics
            sx, sy = width / k.width, height / k.height
            intr = dataclasses.replace(
                k, width=width, height=height, fx=k.fx * sx, cx=k.cx * sx, cy=k.cy * sy
            )
            img, _ = renderers[side].render(
                dataclasses.replace(cam, intrinsics=intr), self.rig.world.solids()
            )
            out.append(img)
        return out[0], out[1]

    def move_arm(self, xyz: np.ndarray) -> None:
        asyncio.run(_command(self.rig, [_mp(xyz)]))
        self.gripper_mm = np.asarray(xyz, float)


def _mp(xyz: np.ndarray) -> bytes:
    return f"MP {xyz[0]:.1f},{xyz[1]:.1f},{xyz[2]:.1f}\r".encode()


async def _command(rig: SimRig, commands: list[bytes]) -> None:
    for c in commands:
        await rig.arm.handle(c)
    if rig.arm.error_state:
        raise RuntimeError(f"bench scene: the arm refused {commands}: {rig.arm.error_reason}")


def scenes(n: int, seed: int = 1) -> list[Scene]:
    """``n`` scenes spread over the experiment's three δ ranges."""
    per_range = -(-n // 3)
    specs = trials(Scenario(), per_range, seed)
    # Round-robin over the ranges, so that a few scenes still cover all three.
    order = [specs[k * per_range + i] for i in range(per_range) for k in range(3)][:n]
    return [_scene(spec) for spec in order]


def _scene(spec: TrialSpec) -> Scene:
    rig = make_rig(spec)
    o = np.array(spec.object_base_mm, float)
    u = o[:2] / np.hypot(o[0], o[1])
    # A 25 mm box on the table beyond the object and to one side: bright, bigger than the
    # object, in view of both cameras.
    rig.add_distractor(o[0] + 45 * u[0] + 30 * u[1], o[1] + 45 * u[1] - 30 * u[0], 0.0, 25.0)
    # 60 % of the way from the trial's start: the start itself can leave the stripes cut by
    # the image border (the grasp loop searches then), and the bench wants them whole.
    p = o + 0.6 * (np.array(spec.gripper_start_mm) - o)
    asyncio.run(_command(rig, [b"NT\r", _mp(p), b"GW 32\r"]))
    rig.initialize()
    return Scene(spec, rig, p)


def digest(pairs: list[Pair]) -> str:
    """A fingerprint of the frames (every method reports it: the same frames for all)."""
    h = hashlib.sha1()
    for left, right in pairs:
        h.update(left.tobytes())
        h.update(right.tobytes())
    return h.hexdigest()[:16]


def size_renderers(scene: Scene, width: int, height: int) -> dict[str, Renderer]:
    """Renderers of another size with the scene's own light, blur and noise (in pixels)."""
    return {
        side: Renderer(width, height, r.imaging, seed=scene.rig.camera_seeds[side])
        for side, r in scene.rig.renderers.items()
    }
