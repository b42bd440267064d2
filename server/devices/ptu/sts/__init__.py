"""A pan-tilt head of two Feetech STS3215 servos (docs/so101.md)."""

from server.devices.ptu.sts.config import StsPanTiltConfig
from server.devices.ptu.sts.driver import StsPanTilt
from server.devices.registry import DeviceType

DEVICE = DeviceType("ptu", StsPanTiltConfig, StsPanTilt)
