"""The ISEL CNC controller driving the camera stand's three axes (binary protocol)."""

from server.devices.registry import DeviceType
from server.devices.stand.isel.config import StandConfig
from server.devices.stand.isel.driver import IselStand

DEVICE = DeviceType("stand", StandConfig, IselStand)
