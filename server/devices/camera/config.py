"""What a camera is and when its frames count as faulty."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class CameraConfig:
    type: str = "opencv"
    """Its driver (``server.devices.registry``): ``opencv``, any source OpenCV opens. On the
    embedded simulated rig every camera is rendered in-process instead, whatever its type,
    as every serial device is put on the simulator's pseudo-terminal."""
    source: str = "0"
    """``"0"``: a device index; a file path (replayed in a loop); or a URL (an MJPEG stream)."""
    fps: float = 25.0
    """Frames per second: the CCIR cameras run at 25; files are paced to it."""
    frame_timeout_s: float = 2.0
    """No frame for this long is a 'no frames' fault."""
    frozen_after: int = 10
    """This many identical consecutive frames are a 'frozen' fault (sensor noise makes real
    consecutive frames differ)."""
    black_level: float = 8.0
    """A frame whose mean grey level is below this is a 'black frame' fault."""
    poll_interval_s: float = 0.2
    """How often the health of the frame stream is checked."""
    on_demand: bool = False
    """In-process sources only (the embedded simulated rig): render a frame when a look asks
    for one instead of at ``fps``. The experiments run so at device time 0, where how many
    frames a free-running camera renders between two looks depends on wall time, and with
    it the frames' noise: on demand, a trial is a function of its seed."""

    def __post_init__(self) -> None:
        positive = (self.fps, self.frame_timeout_s, self.poll_interval_s)
        if not all(math.isfinite(v) and v > 0 for v in positive):
            raise ValueError("fps, frame_timeout_s and poll_interval_s must be positive")
        if self.frozen_after < 2:
            raise ValueError("frozen_after must be at least 2 (frames compare in pairs)")
        if not 0 <= self.black_level <= 255:
            raise ValueError("black_level must be a grey level, 0-255")
