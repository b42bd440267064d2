"""The vision pipeline and the estimate: pure code, no I/O, nothing from server.sim."""
