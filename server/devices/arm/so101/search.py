"""Where an SO-101's gripper is looked for when the cameras do not both see it.

As the Movemaster's sweep (section 6 of the paper: the gripper is moved until it is
found), scaled to the SO-101's reach: radii from the middle of its level-gripper band
outwards and inwards, headings from straight ahead outwards, higher first. Poses the
workspace or the nominal model refuse are left out.
"""

from __future__ import annotations

import math

from server.devices.arm.kinematics import Workspace
from server.devices.arm.so101.kinematics import So101Geometry, solve

RADII_MM = (310.0, 340.0, 290.0, 370.0)
HEADINGS_DEG = (0.0, 12.0, -12.0, 24.0, -24.0)
HEIGHTS_MM = (110.0, 70.0)


def search_poses(geom: So101Geometry, workspace: Workspace) -> list[tuple[float, float, float]]:
    poses = []
    for r in RADII_MM:
        for heading in HEADINGS_DEG:
            for z in HEIGHTS_MM:
                yaw = math.radians(heading)
                x, y = r * math.cos(yaw), r * math.sin(yaw)
                if workspace.check(x, y, z)[0] and solve(geom, x, y, z, 0.0, 0.0)[0] is not None:
                    poses.append((x, y, z))
    return poses
