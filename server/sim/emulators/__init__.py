"""Byte-level emulators of the rig's serial devices, one module per protocol."""
