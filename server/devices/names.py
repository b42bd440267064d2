"""The rig's device names, defined once: the config's tables, the API, the event log, the
ports file and the dashboard (through the API) all use these."""

from __future__ import annotations

SIDES = ("left", "right")
ARM = "arm"
STAND = "stand"


def ptu(side: str) -> str:
    return f"ptu_{side}"


def camera(side: str) -> str:
    return f"camera_{side}"


SERIAL = (ptu("left"), ptu("right"), STAND, ARM)
"""The paper's rig's serial devices, in the order they are listed."""
CAMERAS = tuple(camera(s) for s in SIDES)
