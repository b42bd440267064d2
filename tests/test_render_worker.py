"""The embedded rig's frames rendered in a worker process: the same frames, and no dependence
on it (the rig renders in-process while it starts, and for good if it dies)."""

from __future__ import annotations

import asyncio
import os
import signal
from pathlib import Path

import numpy as np
import pytest
from rig_support import embedded_daemon

from server.daemon.config import DaemonConfig
from server.sim.rig import SimRig

pytestmark = pytest.mark.slow  # `make test-fast` leaves this file out


async def _started(rig: SimRig, tmp: Path) -> SimRig:
    await rig.start(tmp)
    if rig._worker is not None:
        assert rig._worker.wait_ready(30.0)
    return rig


async def test_worker_frames_are_the_in_process_frames(tmp_path: Path) -> None:
    here = await _started(SimRig(seed=5, time_scale=0.0), tmp_path / "a")
    there = await _started(SimRig(seed=5, time_scale=0.0, render_process=True), tmp_path / "b")
    try:
        assert there._worker is not None and there._worker.alive
        for k in range(4):
            for rig in (here, there):  # the same scene change on both
                rig.place_object(280.0 + 8 * k, -15.0 + 10 * k, 40.0)
            for side in ("left", "right"):
                a, b = here.camera_frame(side), there.camera_frame(side)
                assert a is not None and b is not None
                assert a.shape == b.shape == (576, 768) and a.dtype == b.dtype == np.uint8
                # Noise included: the worker's renderers have the rig's seeds.
                assert np.array_equal(a, b), (k, side, int(np.abs(a.astype(int) - b).max()))
    finally:
        await here.close()
        await there.close()


async def test_a_dead_worker_leaves_the_rig_rendering_in_process(tmp_path: Path) -> None:
    rig = await _started(SimRig(seed=1, time_scale=0.0, render_process=True), tmp_path)
    try:
        worker = rig._worker
        assert worker is not None
        assert rig.camera_frame("left") is not None
        os.kill(worker._proc.pid, signal.SIGKILL)
        worker._proc.wait(5)
        frames = [rig.camera_frame(side) for side in ("left", "right", "left")]
        assert all(f is not None and f.shape == (576, 768) for f in frames)
        assert rig._worker is None  # given up on, once
        assert float(frames[0].mean()) > 8  # a real frame, not a black one
    finally:
        await rig.close()


async def test_the_daemon_renders_in_a_worker_by_default_and_stops_it() -> None:
    cfg = DaemonConfig()
    assert cfg.rig.render_process is True
    cfg.rig.time_scale = 0.0
    async with embedded_daemon(cfg) as (sup, _ctl):
        assert sup.rig is not None and sup.rig._worker is not None
        worker = sup.rig._worker
        assert worker.wait_ready(30.0)
        cam = sup.devices["camera_left"]
        seq = cam.latest().seq  # type: ignore[attr-defined]
        await asyncio.sleep(0.5)
        assert cam.latest().seq > seq + 5  # type: ignore[attr-defined]  # frames flow
        assert sup.rig._worker is worker  # from the worker, not a fallback
    assert not worker.alive
