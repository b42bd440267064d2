"""A device type from outside ``server``: an arm registered by a test.

A folder (this package: ``config.py``, ``driver.py``, ``DEVICE``) and one registry line,
``registry.register("fake_arm", "fake_arm")``, are all a new type needs.
"""

from fake_arm.config import FakeArmConfig
from fake_arm.driver import FakeArm
from server.devices.registry import DeviceType

DEVICE = DeviceType("arm", FakeArmConfig, FakeArm)
