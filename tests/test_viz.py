"""The 3-D view: served on 127.0.0.1, its scene after a grasp, the truth layer only with a rig."""

from __future__ import annotations

import asyncio
import threading
from collections.abc import Callable
from typing import Any

import aiohttp
import msgspec
import numpy as np
import pytest
import viser
import websockets.asyncio.client
from conftest import until as _until
from rig_support import embedded_daemon
from viser._messages import GuiUpdateMessage, ViewerCameraMessage
from websockets.typing import Subprotocol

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


async def test_set_show_truth_is_handed_to_the_loop(viz: VizService) -> None:
    await _until(lambda: "/truth/cameras/left/plane" in viz.nodes)
    loop_thread = threading.current_thread()
    seen: list[threading.Thread] = []
    set_show_truth = viz.set_show_truth

    def recording(on: bool) -> None:
        seen.append(threading.current_thread())
        set_show_truth(on)

    viz.set_show_truth = recording  # type: ignore[method-assign]
    await asyncio.to_thread(viz.set_show_truth_threadsafe, False)
    await _until(lambda: not [n for n in viz.nodes if n.startswith("/truth")])
    assert seen == [loop_thread]
    assert "/controller/arm" in viz.nodes and "/table" in viz.nodes
    await asyncio.to_thread(viz.set_show_truth_threadsafe, True)
    await _until(lambda: "/truth/cameras/right/frustum" in viz.nodes)


async def _viewer(port: int) -> Any:
    """A viser client as the browser's is, at the message level; it counts as connected
    once it has sent its camera."""
    viewer = await websockets.asyncio.client.connect(
        f"ws://127.0.0.1:{port}", subprotocols=[Subprotocol(f"viser-v{viser.__version__}")]
    )
    camera = ViewerCameraMessage(
        (1.0, 0.0, 0.0, 0.0), (1.0, 1.0, 1.0), 1.0, 0.01, 100.0, 480, 640, (0.0, 0.0, 0.0),
        (0.0, 0.0, 1.0),
    )  # fmt: skip
    await _send(viewer, camera)
    return viewer


async def _send(viewer: Any, message: Any) -> None:
    await viewer.send(msgspec.msgpack.encode(message.as_serializable_dict()))


async def test_a_viewer_hides_the_truth_for_itself_only(viz: VizService) -> None:
    await _until(lambda: "/truth/object" in viz.nodes)
    a, b = await _viewer(viz.port or 0), await _viewer(viz.port or 0)
    try:
        await _until(lambda: len(viz.toggles) == 2)
        (_, mine), (_, theirs) = sorted(viz.toggles.items())  # by client id: a, then b
        await _send(a, GuiUpdateMessage(mine.box._impl.uuid, {"value": False}))
        await _until(lambda: mine.layer.visible is False)
        assert theirs.layer.visible is True and theirs.box.value is True
        assert viz.show_truth and "/truth/object" in viz.nodes  # still sent to everyone
        # Setting the handle's attributes reaches no one else's: the other viewer's
        # checkbox still works, and the daemon's state is not on any handle a viewer has.
        await _send(a, GuiUpdateMessage(mine.box._impl.uuid, {"update_cb": []}))
        await _send(b, GuiUpdateMessage(theirs.box._impl.uuid, {"value": False}))
        await _until(lambda: theirs.layer.visible is False)
        await _send(b, GuiUpdateMessage(theirs.box._impl.uuid, {"value": True}))
        await _until(lambda: theirs.layer.visible is True)
        assert viz.show_truth and "/truth/object" in viz.nodes
    finally:
        await a.close()
        await b.close()
    await _until(lambda: not viz.toggles)


async def test_object_planes_pass_through_the_gripper_across_each_axis(daemon) -> None:
    sup, _ = daemon
    truth = sup.rig.truth()
    view = truth_view(truth, (768, 576))
    nodes = truth_layer(view)
    p = np.array(truth.gripper.position_mm) / 1000
    for side in ("left", "right"):
        cam = truth.cameras[side]
        c, d = np.array(cam.centre_mm) / 1000, np.array(cam.optical_axis)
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
