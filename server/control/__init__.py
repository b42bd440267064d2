"""Controllers (pure) and the asyncio loops that run them on the daemon's devices."""
