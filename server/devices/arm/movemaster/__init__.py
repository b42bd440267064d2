"""The Mitsubishi Movemaster EX drive unit (RS-232 ASCII commands, plus ``GW``)."""

from server.devices.arm.movemaster.config import ArmConfig
from server.devices.arm.movemaster.driver import MovemasterArm
from server.devices.registry import DeviceType

DEVICE = DeviceType("arm", ArmConfig, MovemasterArm)
