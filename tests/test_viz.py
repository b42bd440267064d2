"""The 3-D view: served on 127.0.0.1, its scene after a grasp, the truth layer only with a rig."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable
from types import SimpleNamespace
from typing import Any

import aiohttp
import numpy as np
import pytest
from conftest import until as _until
from rig_support import embedded_daemon

from server.daemon.config import DaemonConfig
from server.daemon.supervisor import Supervisor
from server.viz import VizService
from server.viz.layers import truth_layer
from server.viz.views import truth_view


@pytest.fixture
async def daemon():
    async with embedded_daemon() as rig:
        yield rig


@pytest.fixture
async def viz(daemon):
    sup, ctl = daemon
    service = VizService(sup, ctl, "127.0.0.1", 0)
    await service.start()
    try:
        yield service
    finally:
        await service.close()


class FakeControl:
    """Emits control events as ControlService does (for a daemon without a rig)."""

    def __init__(self) -> None:
        self.listeners: list[Callable[[str, dict[str, Any]], None]] = []

    def subscribe(self, listener: Callable[[str, dict[str, Any]], None]) -> Callable[[], None]:
        self.listeners.append(listener)
        return lambda: self.listeners.remove(listener)

    def emit(self, kind: str, data: dict[str, Any]) -> None:
        for listener in list(self.listeners):
            listener(kind, data)


def repetition(grasp_id: str, n: int, arm: list[float], estimate: list[float]) -> dict[str, Any]:
    return {
        "id": grasp_id,
        "repetition": n,
        "time": 0.0,
        "arm_mm": arm,
        "estimate_mm": estimate,
        "error_mm": [e - 40.0 * (i == 0) for i, e in enumerate(estimate)],
        "command_mm": [0.6 * e for e in estimate],
        "reached": False,
        "compute_ms": 1.0,
    }


async def test_serves_the_viser_client_on_loopback(viz: VizService) -> None:
    assert viz.port
    async with (
        aiohttp.ClientSession() as session,
        session.get(f"http://127.0.0.1:{viz.port}/") as resp,
    ):
        assert resp.status == 200
        body = await resp.text()
    assert "<html" in body.lower()
    await _until(lambda: {"/robot", "/table"} <= set(viz.nodes))


async def test_scene_after_a_grasp_holds_the_path_and_the_truth(daemon, viz: VizService) -> None:
    _, ctl = daemon
    record = ctl.start_grasp()
    await asyncio.wait_for(ctl.wait(record.id), 60)
    reps = record.repetitions
    assert reps, record.reason
    await _until(
        lambda: (
            viz.grasp.outcome is not None
            and len(getattr(viz.nodes.get("/controller/path/gripper"), "points_m", ())) == len(reps)
        )
    )
    nodes = viz.nodes
    # The controller's layer: one point per repetition, P and P + estimate.
    path = np.array(nodes["/controller/path/gripper"].points_m)  # type: ignore[union-attr]
    objects = np.array(nodes["/controller/path/object"].points_m)  # type: ignore[union-attr]
    arm = np.array([r["arm_mm"] for r in reps]) / 1000
    est = np.array([r["estimate_mm"] for r in reps]) / 1000
    assert np.allclose(path, arm) and np.allclose(objects, arm + est)
    for name in ("/controller/gripper", "/controller/object", "/controller/reference"):
        assert name in nodes
    if len(reps) >= 2:
        assert len(nodes["/controller/path/line"].segments_m) == len(reps) - 1  # type: ignore[union-attr]
    assert not [n for n in nodes if n.startswith("/controller") and "camera" in n]
    # The truth layer: both cameras with their object planes, the stand, the true path.
    for side in ("left", "right"):
        for part in ("frustum", "axis", "plane"):
            assert f"/truth/cameras/{side}/{part}" in nodes
    for name in ("/truth/stand/column", "/truth/gripper/jaws", "/truth/object", "/robot"):
        assert name in nodes
    assert len(nodes["/truth/path/gripper"].points_m) == len(reps)  # type: ignore[union-attr]


async def test_truth_checkbox_is_handed_to_the_loop(viz: VizService) -> None:
    await _until(lambda: "/truth/cameras/left/plane" in viz.nodes)
    loop_thread = threading.current_thread()
    seen: list[threading.Thread] = []
    set_show_truth = viz.set_show_truth

    def recording(on: bool) -> None:
        seen.append(threading.current_thread())
        set_show_truth(on)

    viz.set_show_truth = recording  # type: ignore[method-assign]
    # As viser calls it: from one of its own threads, with a GUI event.
    event = SimpleNamespace(target=SimpleNamespace(value=False))
    await asyncio.to_thread(viz._on_truth_checkbox, event)
    await _until(lambda: not [n for n in viz.nodes if n.startswith("/truth")])
    assert seen == [loop_thread]
    assert "/controller/arm" in viz.nodes and "/table" in viz.nodes
    await asyncio.to_thread(viz.set_show_truth_threadsafe, True)
    await _until(lambda: "/truth/cameras/right/frustum" in viz.nodes)


async def test_object_planes_pass_through_the_gripper_across_each_axis(daemon) -> None:
    sup, _ = daemon
    truth = sup.rig.truth()
    view = truth_view(truth, (768, 576))
    nodes = truth_layer(view)
    p = np.array(truth["gripper"]["position_mm"]) / 1000
    for side in ("left", "right"):
        cam = truth["cameras"][side]
        c, d = np.array(cam["centre_mm"]) / 1000, np.array(cam["optical_axis"])
        corners = np.array(nodes[f"/truth/cameras/{side}/plane"].corners_m)  # type: ignore[union-attr]
        assert np.allclose((corners - p) @ d, 0.0, atol=1e-6)  # Π ⟂ axis, through P
        centre = corners.mean(axis=0)
        assert np.allclose(np.cross(centre - c, d), 0.0, atol=1e-6)  # the axis pierces it
        start, _ = nodes[f"/truth/cameras/{side}/axis"].segments_m[0]  # type: ignore[union-attr]
        assert np.allclose(start, c)


async def test_no_truth_layer_and_no_cameras_without_a_rig() -> None:
    sup = Supervisor(DaemonConfig(), devices=[])
    await sup.start()
    assert sup.rig is None
    control = FakeControl()
    viz = VizService(sup, control, "127.0.0.1", 0)  # type: ignore[arg-type]
    await viz.start()
    try:
        control.emit("grasp_started", {"id": "g1", "method": "paper"})
        control.emit("grasp_repetition", repetition("g1", 1, [250, 0, 200], [50, 0, -150]))
        control.emit("grasp_repetition", repetition("g1", 2, [270, 0, 110], [30, 0, -60]))
        await _until(lambda: "/controller/path/line" in viz.nodes)
        names = set(viz.nodes)
        assert not [n for n in names if n.startswith("/truth") or "camera" in n]
        pts = viz.nodes["/controller/path/object"].points_m  # type: ignore[union-attr]
        assert np.allclose(pts, [[0.3, 0, 0.05], [0.3, 0, 0.05]])
        # A new grasp starts a new path.
        control.emit("grasp_started", {"id": "g2", "method": "paper"})
        await _until(lambda: "/controller/path/gripper" not in viz.nodes)
    finally:
        await viz.close()
        await sup.close()
