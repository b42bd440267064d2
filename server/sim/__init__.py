"""The simulated rig: world model, renderer and byte-level device emulators.

Nothing in server.pipeline, server.control or server.devices may import this package
(an import-linter contract enforces it): the controller never sees simulator truth.
"""
