"""Recording to MCAP files (Foxglove): device states, grasps and camera frames."""

from server.recording.mcap_file import read_messages
from server.recording.recorder import CHANNELS, Recorder

__all__ = ["CHANNELS", "Recorder", "read_messages"]
