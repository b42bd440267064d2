"""Directed Perception pan-tilt units (PTU-46 ASCII protocol)."""

from server.devices.ptu.dperception.config import PtuConfig
from server.devices.ptu.dperception.driver import PanTiltUnit
from server.devices.registry import DeviceType

DEVICE = DeviceType("ptu", PtuConfig, PanTiltUnit)
