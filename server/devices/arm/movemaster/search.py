"""Where a Movemaster's gripper is looked for when the cameras do not both see it.

Section 6 of the paper: the gripper is moved until it is found. The cameras see only a
narrow pencil round the object they verge on, wider across the baseline (the images' long
side, robot y) than along it, so the sweep is radial lines, waypoints a segment apart that
the controller watches while the arm moves between them: headings from straight ahead
outwards, at a height above what stands on the table first (a search must not knock
anything over), a lower pass last. Poses outside the configured workspace are left out.
"""

from __future__ import annotations

import math

from server.devices.arm.kinematics import Workspace

RADII_MM = (210.0, 270.0, 330.0, 390.0)
"""A line's waypoints: a view's pencil is about 40 mm deep along x at the scan height, and
frames are looked at on the way, so the waypoints only bound how far a sighting is passed."""
HEADINGS_DEG = (0.0, 20.0, -20.0, 40.0, -40.0, 60.0, -60.0)
"""A view's pencil is about 120 mm wide across at the scan height: 20° apart at 330 mm."""
HEIGHTS_MM = (150.0, 110.0)
"""The jaws reach 18 mm below P: at 150 mm they clear what stands up to 130 mm (an
object on a tall post is some 100 mm, a moving joint-interpolated line dips a few mm); 110
only if that found nothing."""


def search_poses(workspace: Workspace) -> list[tuple[float, float, float]]:
    poses = []
    for z in HEIGHTS_MM:
        for heading in HEADINGS_DEG:
            yaw = math.radians(heading)
            for r in RADII_MM:
                xyz = (r * math.cos(yaw), r * math.sin(yaw), z)
                if workspace.check(*xyz)[0]:
                    poses.append(xyz)
    return poses
