"""One grabbed image with the instant it was exposed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

CCIR_SIZE = (768, 576)
"""Width and height of the rig's CCIR frames (the Sony AVC-D7CE on the frame grabber), in
pixels: the simulator renders them, the 3-D view and the bench assume them until a frame
says otherwise."""


@dataclass(frozen=True)
class Frame:
    image: np.ndarray
    """Grey levels, uint8, height x width. Read-only: frames are shared between consumers."""
    t_exposure: float
    """``time.monotonic()`` instant the frame was exposed (at the latest)."""
    seq: int
    """Counts the camera's frames from 1, across reconnects."""
    camera: str
    """The camera's configured name (``camera_left``, ``camera_right``)."""

    @property
    def height(self) -> int:
        return int(self.image.shape[0])

    @property
    def width(self) -> int:
        return int(self.image.shape[1])
