"""The live view in Foxglove: the recorder's channels, served over Foxglove's websocket."""

from server.foxglove.service import FoxgloveService

__all__ = ["FoxgloveService"]
