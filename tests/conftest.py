"""Helpers every test module shares: waiting for a condition, and the rig being ready.

Import them by name (``from conftest import until``): pytest puts this folder on the path.
The embedded rig's own fixtures are in ``rig_support``, the API's in ``api_support``.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from typing import Any

POLL_S = 0.01


async def until(cond: Callable[[], Any], timeout: float = 10.0, what: str = "condition") -> float:
    """Wait until ``cond()`` is true, polling; returns the seconds it took.

    AssertionError naming ``what`` after ``timeout`` seconds (wall time: a bound on how long
    a broken test hangs, never what a test asserts about the code's speed).
    """
    start = time.monotonic()
    while not cond():
        if time.monotonic() - start > timeout:
            raise AssertionError(f"{what} not met within {timeout} s")
        await asyncio.sleep(POLL_S)
    return time.monotonic() - start


async def wait_ready(sup: Any, timeout: float = 30.0) -> float:
    """Until the supervisor says every device is ready (``snapshot()["ready"]``)."""
    try:
        return await until(lambda: sup.snapshot()["ready"], timeout, "rig ready")
    except AssertionError:
        raise AssertionError(f"rig not ready: {sup.snapshot()['devices']}") from None
