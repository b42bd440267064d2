"""Where a Movemaster's gripper is looked for when the cameras do not both see it.

A systematic sweep in front of the base at the heights the cameras look at (section 6 of
the paper: the gripper is moved until it is found): radii from the middle of the reach
outwards and inwards, headings from straight ahead outwards, higher first. Poses outside
the configured workspace are left out.
"""

from __future__ import annotations

import math

from server.devices.arm.kinematics import Workspace

RADII_MM = (230.0, 270.0, 200.0, 310.0)
HEADINGS_DEG = (0.0, 12.0, -12.0, 24.0, -24.0)
HEIGHTS_MM = (110.0, 70.0)


def search_poses(workspace: Workspace) -> list[tuple[float, float, float]]:
    poses = []
    for r in RADII_MM:
        for heading in HEADINGS_DEG:
            for z in HEIGHTS_MM:
                yaw = math.radians(heading)
                xyz = (r * math.cos(yaw), r * math.sin(yaw), z)
                if workspace.check(*xyz)[0]:
                    poses.append(xyz)
    return poses
