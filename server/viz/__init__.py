"""The 3-D view of the rig (viser): the controller's estimates and, simulated, the truth."""

from server.viz.service import VizService

__all__ = ["VizService"]
