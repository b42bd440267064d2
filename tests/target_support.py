"""Three objects in view, and where the simulator's truth says each is seen (no tests here)."""

from __future__ import annotations

import numpy as np
from conftest import until

from server.daemon.control import ControlService
from server.sim.rig import SimRig

ROW_Y_MM = (0.0, -35.0, 35.0)
"""Objects 0, 1, 2: the default object and two more beside it, 35 mm apart across the
gripper's axis (the open jaws straddle one and clear its neighbours)."""


def three_objects(rig: SimRig) -> None:
    """Objects 1 and 2 beside the default object 0, all on 40 mm posts at x = 300 mm."""
    for y in ROW_Y_MM[1:]:
        rig.add_object(300.0, y, 40.0)


async def verged(ctl: ControlService) -> None:
    """Until both heads are centred on an object (each on one of its own choosing): the
    operator clicks on a view that has stopped moving."""
    errors = ctl.vergence.last_error_px
    await until(lambda: all(e is not None and e <= 2.0 for e in errors.values()), 20, "verged")


def seen_at(rig: SimRig, index: int, side: str = "left") -> tuple[float, float]:
    """Where object ``index``'s centroid is in ``side``'s image, by the true camera."""
    centroid = np.array([rig.truth().objects[index].centroid_mm])
    u, v = rig.world.camera(side).project(centroid)[0]
    return float(u), float(v)


def nearest(rig: SimRig, uv: list[float] | tuple[float, float], side: str) -> int:
    """The object whose true centroid is seen nearest to ``uv`` in ``side``'s image."""
    seen = [seen_at(rig, o.index, side) for o in rig.truth().objects]
    return int(np.argmin([np.hypot(u - uv[0], v - uv[1]) for u, v in seen]))


def held(rig: SimRig) -> list[int]:
    return [o.index for o in rig.truth().objects if o.held]
