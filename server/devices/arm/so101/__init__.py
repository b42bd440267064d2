"""LeRobot's SO-101 arm: six Feetech STS3215 servos on one bus (docs/so101.md)."""

from server.devices.arm.so101.config import So101Config
from server.devices.arm.so101.driver import So101Arm
from server.devices.registry import DeviceType

DEVICE = DeviceType("arm", So101Config, So101Arm)
