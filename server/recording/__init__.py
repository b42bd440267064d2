"""Recording to MCAP files (Foxglove): device states, grasps, camera frames, the rig's frames
and the scene, on the channels that ``channels`` defines for both the recorder and the live
Foxglove server."""

from server.recording.channels import CHANNELS, ChannelSpec
from server.recording.mcap_file import read_messages
from server.recording.recorder import Recorder

__all__ = ["CHANNELS", "ChannelSpec", "Recorder", "read_messages"]
