"""The simulated rig: emulators on pseudo-terminals, the world they move, two cameras.

``SimRig`` is what both ``graspd sim`` (a process of its own) and ``graspd serve`` with no
config (embedded, same process) run. The drivers talk to it only through the ptys, and the
controller sees it only through those drivers and the camera frames.

Its task surface is what experiments, the API and the 3-D view use: ``initialize`` (the
operator's set-up), ``disturb`` (changes the controller is not told of), ``truth``. The
world's state has one owner, the backend; the emulators are front-ends over it.
"""

from __future__ import annotations

import asyncio
import logging
import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from server.devices import names
from server.devices.camera.frame import CCIR_SIZE
from server.sim.backend import Backend
from server.sim.clock import SimClock
from server.sim.emulators.isel import IselEmulator
from server.sim.emulators.movemaster import MovemasterEmulator
from server.sim.emulators.ptu import PtuEmulator
from server.sim.faults import CAMERA_MODES, FaultSwitch
from server.sim.head import HeadParams, aim_angles
from server.sim.kinematic import KinematicBackend
from server.sim.render import ImagingParams, Renderer
from server.sim.render_worker import RenderWorker, RenderWorkerError
from server.sim.scene import SceneObject
from server.sim.task import (
    BumpPtu,
    DisplaceCarriage,
    Disturbance,
    MoveObject,
    MoveStand,
    component_seeds,
    draw,
)
from server.sim.truth import Truth
from server.sim.world import World

log = logging.getLogger("graspd.sim.rig")
SERIAL_DEVICES = names.SERIAL
CAMERAS = ("left", "right")
PHYSICS = ("mujoco", "kinematic")
DEFAULT_PHYSICS = "mujoco"


def make_backend(physics: str, clock: SimClock) -> Backend:
    if physics == "kinematic":
        return KinematicBackend(clock)
    if physics == "mujoco":
        from server.sim.physics import MujocoBackend  # MuJoCo loads only when used

        return MujocoBackend(clock)
    raise ValueError(f"physics must be one of {', '.join(PHYSICS)}, not {physics!r}")


class SimRig:
    def __init__(
        self,
        seed: int = 0,
        time_scale: float = 1.0,
        *,
        head: HeadParams | None = None,
        imaging: ImagingParams | None = None,
        stand_axes_mm: tuple[float, float, float] = (0.0, 0.0, 0.0),
        obj: SceneObject | None = None,
        aim_error_deg: float = 3.0,
        ptu_zero_rad: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
        kin_error_scale: float = 1.0,
        render_process: bool = False,
        physics: str | None = None,
    ) -> None:
        """``render_process``: the cameras' frames are rendered by a worker process
        (``render_worker``) from ``start`` to ``close``, not by the caller's threads.
        ``physics``: the world's backend, ``mujoco`` (contacts decide) or ``kinematic``
        (nothing touches anything; a geometric hold rule); default ``DEFAULT_PHYSICS``."""
        self.seed = seed
        self.seeds = component_seeds(seed)
        """Each component's seed, spawned from ``seed``."""
        self.clock = SimClock(time_scale)
        self.backend: Backend = make_backend(physics or DEFAULT_PHYSICS, self.clock)
        self.rng = np.random.default_rng(self.seeds["aim"])
        self.disturbance_rng = np.random.default_rng(self.seeds["disturbance"])
        zl_p, zl_t, zr_p, zr_t = ptu_zero_rad
        w, s = self.backend, self.seeds
        self.ptu_left = PtuEmulator(
            w, s["ptu_left"], pan_zero_rad=zl_p, tilt_zero_rad=zl_t, unit="ptu_left"
        )
        self.ptu_right = PtuEmulator(
            w, s["ptu_right"], pan_zero_rad=zr_p, tilt_zero_rad=zr_t, unit="ptu_right"
        )
        self.stand = IselEmulator(w, s["stand"], start_mm=stand_axes_mm)
        self.arm = MovemasterEmulator(w, s["arm"], kin_error_scale=kin_error_scale, unit="arm")
        self.world = World(head or HeadParams(), w, self.ptu_left, self.ptu_right, self.stand)
        self.backend.place(obj or SceneObject(position=np.array([300.0, 0.0, 40.0])))
        self.imaging = imaging or ImagingParams()
        self.camera_seeds = {side: s[f"camera_{side}"] for side in CAMERAS}
        """Each camera's renderer seed (its table texture and noise), wherever it renders."""
        self.renderers = {
            side: Renderer(*CCIR_SIZE, self.imaging, seed=s)
            for side, s in self.camera_seeds.items()
        }
        self.render_process = render_process
        self._worker: RenderWorker | None = None
        self.camera_faults = {side: FaultSwitch(CAMERA_MODES) for side in CAMERAS}
        self._last: dict[str, np.ndarray] = {}
        self._aim_error = math.radians(aim_error_deg)
        self.ports: dict[str, str] = {}

    @property
    def emulators(self) -> dict[str, Any]:
        return {
            "ptu_left": self.ptu_left,
            "ptu_right": self.ptu_right,
            "stand": self.stand,
            "arm": self.arm,
        }

    async def start(self, workdir: Path | str) -> dict[str, str]:
        """Start every emulator on a pty under ``workdir``; returns the ports by device."""
        workdir = Path(workdir)
        workdir.mkdir(parents=True, exist_ok=True)
        self.initialize()
        if self.render_process and self._worker is None:
            self._worker = RenderWorker(*CCIR_SIZE, self.imaging, self.camera_seeds)
        for name, emu in self.emulators.items():
            self.ports[name] = await emu.start(workdir / name)
        return dict(self.ports)

    async def close(self) -> None:
        await asyncio.gather(*(emu.close() for emu in self.emulators.values()))
        worker, self._worker = self._worker, None
        if worker is not None:
            await asyncio.to_thread(worker.close)

    # -- the task: set-up, disturbances, truth ---------------------------------------------

    def initialize(self) -> None:
        """The operator's set-up: the world at rest, both heads pointed roughly at the object.

        Sets the units' physical positions, so the drivers read them at connect like any
        pose a unit was left in; the aim is off by a few degrees, for vergence to correct.
        """
        self.backend.settle()
        target = self.world.object_centroid()
        axes = self.stand.axes_mm()
        for side, ptu in (("left", self.ptu_left), ("right", self.ptu_right)):
            pan, tilt = aim_angles(self.world.head, side, target, axes)
            pan += self.rng.uniform(-1, 1) * self._aim_error - ptu.pan_zero_rad
            tilt += self.rng.uniform(-1, 1) * self._aim_error - ptu.tilt_zero_rad
            ptu.pan.set_position(round(pan / ptu.resolution_rad))
            ptu.tilt.set_position(round(tilt / ptu.resolution_rad))

    def place_object(
        self, x: float, y: float, z: float, shape: str = "cylinder", **kw: Any
    ) -> SceneObject:
        if shape not in ("cylinder", "box"):
            raise ValueError("shape must be 'cylinder' or 'box'")
        obj = SceneObject(position=np.array([x, y, z], float), shape=shape, **kw)
        self.backend.place(obj)
        return obj

    def add_object(
        self, x: float, y: float, z: float, shape: str = "cylinder", **kw: Any
    ) -> SceneObject:
        """Another object beside those there (``place_object`` replaces the first)."""
        if shape not in ("cylinder", "box"):
            raise ValueError("shape must be 'cylinder' or 'box'")
        obj = SceneObject(position=np.array([x, y, z], float), shape=shape, **kw)
        self.backend.add(obj)
        return obj

    def add_distractor(self, x: float, y: float, z: float = 0.0, size_mm: float = 40.0) -> None:
        self.backend.add(
            SceneObject(
                position=np.array([x, y, z], float),
                shape="box",
                size_mm=(size_mm, size_mm, size_mm / 2),
            )
        )

    def move_stand(
        self,
        x_mm: float | None = None,
        y_mm: float | None = None,
        yaw_deg: float | None = None,
        base_height_mm: float | None = None,
    ) -> None:
        """Move the whole stand on the table (a disturbance the controller is not told of)."""
        st = self.world.head.stand
        st = replace(
            st,
            x_mm=st.x_mm if x_mm is None else x_mm,
            y_mm=st.y_mm if y_mm is None else y_mm,
            yaw_rad=st.yaw_rad if yaw_deg is None else math.radians(yaw_deg),
            base_height_mm=st.base_height_mm if base_height_mm is None else base_height_mm,
        )
        self.world.head = replace(self.world.head, stand=st)

    def bump_ptu(self, side: str, pan_deg: float, tilt_deg: float) -> None:
        ptu = self.ptu_left if side == "left" else self.ptu_right
        ptu.bump(pan_deg, tilt_deg)

    def displace_carriage(self, axis: int, mm: float) -> None:
        """Push a stand carriage by hand (0 left, 1 right, 2 height): the counter keeps."""
        self.stand.displace_to(axis, mm)

    def disturb(self, what: Disturbance | str) -> Disturbance:
        """Apply a disturbance; a kind's name (``task.DISTURBANCES``) draws one with the
        rig's disturbance generator from where the rig is now. Returns what was applied."""
        d = draw(what, self.truth(), self.disturbance_rng) if isinstance(what, str) else what
        if isinstance(d, MoveStand):
            self.move_stand(d.x_mm, d.y_mm, d.yaw_deg, d.base_height_mm)
        elif isinstance(d, DisplaceCarriage):
            self.displace_carriage(d.axis, d.mm)
        elif isinstance(d, BumpPtu):
            self.bump_ptu(d.side, d.pan_deg, d.tilt_deg)
        else:
            assert isinstance(d, MoveObject)
            self.place_object(d.x, d.y, d.z)
        return d

    def set_fault(
        self, device: str, mode: str, count: int | None = None, delay_s: float = 1.0
    ) -> None:
        if device.startswith("camera_"):
            side = device.removeprefix("camera_")
            if side not in self.camera_faults:
                raise ValueError(f"unknown device {device!r}")
            self.camera_faults[side].set(mode, count, delay_s)
        elif device in self.emulators:
            self.emulators[device].faults.set(mode, count, delay_s)
        else:
            raise ValueError(f"unknown device {device!r}")

    def clear_faults(self) -> None:
        for emu in self.emulators.values():
            emu.faults.clear()
        for sw in self.camera_faults.values():
            sw.clear()

    # -- cameras -------------------------------------------------------------------------------

    def render(self, side: str, *, labels: bool = False, noise: bool = True):
        cam, solids = self.world.view(side)
        return self.renderers[side].render(cam, solids, labels=labels, noise=noise)

    def camera_frame(self, side: str) -> np.ndarray | None:
        """A frame as the grabber gets it (camera faults applied); None: no frame."""
        fault = self.camera_faults[side].take()
        if fault is not None:
            if fault.mode == "no_frames":
                return None
            if fault.mode == "black":
                return np.zeros(CCIR_SIZE[::-1], np.uint8)
            if fault.mode == "frozen" and side in self._last:
                return self._last[side]
        img = self._worker_frame(side)
        if img is None:
            img, _ = self.render(side)
        self._last[side] = img
        return img

    def _worker_frame(self, side: str) -> np.ndarray | None:
        worker = self._worker
        if worker is None:
            return None
        try:
            return worker.render(side, *self.world.view(side))
        except RenderWorkerError as e:
            # The cameras must not die with a helper process: render here from now on (said
            # once: the other camera's thread may find the worker gone too).
            if self._worker is worker:
                self._worker = None
                log.warning("event=render_worker_lost error=%s (rendering in-process)", e)
                worker.close()
            return None

    def truth(self) -> Truth:
        return self.world.truth()
