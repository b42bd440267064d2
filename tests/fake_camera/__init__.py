"""A camera type from outside ``server``, registered by a test: a folder with ``DEVICE``
and one registry line, as for tests/fake_arm.

Its settings extend the camera contract's (``CameraConfig``) with a key of its own, and its
driver draws a test card: a bright square on a dark ground whose place a test can read.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from server.devices.camera.config import CameraConfig
from server.devices.camera.inprocess import InProcessCamera
from server.devices.events import EventBus
from server.devices.registry import DeviceType


@dataclass
class FakeCameraConfig(CameraConfig):
    type: str = "fake_camera"
    square_at: tuple[int, int] = (100, 50)
    """Where the test card's 20-pixel square starts (u, v)."""


class FakeCamera(InProcessCamera):
    def __init__(self, name: str, config: FakeCameraConfig, bus: EventBus | None) -> None:
        super().__init__(name, config, bus, self._card)
        self.card_config = config

    def _card(self) -> np.ndarray:
        image = np.full((576, 768), 20, np.uint8)
        u, v = self.card_config.square_at
        image[v : v + 20, u : u + 20] = 230
        image += np.random.default_rng().integers(0, 3, image.shape, dtype=np.uint8)
        return image


DEVICE = DeviceType("camera", FakeCameraConfig, FakeCamera)
