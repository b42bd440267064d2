"""The cameras over HTTP: MJPEG streams, snapshots, the overlay, and one-shot tickets."""

from __future__ import annotations

import asyncio

import api_support
import cv2
import numpy as np
import pytest
from api_support import AUTH, read_parts
from conftest import until

from server.api.context import API_STATE
from server.api.overlay import parallelogram
from server.pipeline.segmentation import Blob

# The shared fixtures, bound under names that no test argument shadows.
make_client_fixture = api_support.make_client_fixture
rig_fixture = api_support.rig_fixture


def decode(jpeg: bytes) -> np.ndarray:
    assert jpeg[:2] == b"\xff\xd8" and jpeg[-2:] == b"\xff\xd9"
    img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_UNCHANGED)
    assert img is not None
    return img


async def ticket(client, scope: str = "ws") -> str:
    resp = await client.post("/api/v1/auth/ticket", json={"scope": scope}, headers=AUTH)
    assert resp.status == 200
    body = await resp.json()
    assert body["expires_in_s"] > 0
    return str(body["ticket"])


@pytest.mark.parametrize("side", ["left", "right"])
async def test_mjpeg_stream_gives_frames(rig, make_client, side) -> None:
    sup, ctl = rig
    client = await make_client(sup, ctl)
    resp = await client.get(f"/api/v1/cameras/{side}/stream")
    assert resp.status == 200
    frames = await read_parts(resp, 2)
    images = [decode(f) for f in frames]
    assert all(img.shape == (576, 768) for img in images)  # grey, full size
    resp.close()


async def test_the_overlay_and_a_snapshot(rig, make_client) -> None:
    sup, ctl = rig
    client = await make_client(sup, ctl)
    resp = await client.get("/api/v1/cameras/left/snapshot", params={"overlay": "1"})
    assert resp.status == 200 and resp.content_type == "image/jpeg"
    img = decode(await resp.read())
    assert img.shape == (576, 768, 3)
    # Colour drawn on grey: somewhere the channels differ (the centre mark at least).
    assert int(np.abs(img[:, :, 2].astype(int) - img[:, :, 0]).max()) > 60
    resp = await client.get("/api/v1/cameras/right/snapshot")
    assert resp.status == 200 and decode(await resp.read()).shape == (576, 768)
    for bad in [("/api/v1/cameras/middle/snapshot", 404), ("/api/v1/cameras/left/snapshot?"
                "overlay=maybe", 422), ("/api/v1/cameras/left/stream?fps=3", 422)]:  # fmt: skip
        resp = await client.get(bad[0])
        assert resp.status == bad[1] and "error" in await resp.json()


async def test_each_frame_is_encoded_once_for_all_viewers_and_only_while_watched(
    rig, make_client
) -> None:
    sup, ctl = rig
    client = await make_client(sup, ctl)
    streams = client.app[API_STATE].streams
    a = await client.get("/api/v1/cameras/left/stream")
    b = await client.get("/api/v1/cameras/left/stream")
    got_a, got_b = await asyncio.gather(read_parts(a, 6), read_parts(b, 6))
    encoder = streams.encoders[("left", False)]
    # Twelve frames delivered; about six encoded (one viewer may be a frame behind).
    assert encoder.encoded <= 8, encoder.encoded
    assert set(got_a) & set(got_b)  # the very same bytes went to both
    assert ("right", False) not in streams.encoders  # nobody asked for it
    a.close()
    b.close()
    await until(lambda: encoder._task is None, what="the encoder stopped")
    encoded = encoder.encoded
    await asyncio.sleep(0.3)
    assert encoder.encoded == encoded


async def test_streams_and_the_websocket_need_a_fresh_ticket_when_reads_are_protected(
    rig, make_client
) -> None:
    sup, ctl = rig
    client = await make_client(sup, ctl, protect_reads=True)
    for url in ["/api/v1/cameras/left/stream", "/api/v1/cameras/left/snapshot", "/api/v1/ws"]:
        resp = await client.get(url)
        assert resp.status == 401, url
        assert (await resp.json())["error"]["code"] == "unauthorized"
    assert (await client.get("/api/v1/state")).status == 401
    assert (await client.get("/api/v1/state", headers=AUTH)).status == 200

    t = await ticket(client, "cameras/left/stream")
    resp = await client.get("/api/v1/cameras/left/stream", params={"token": t})
    assert resp.status == 200
    assert len(await read_parts(resp, 2)) == 2
    resp.close()
    # Used once: refused the second time, on any route that takes tickets.
    for url in ["/api/v1/cameras/left/stream", "/api/v1/cameras/left/snapshot", "/api/v1/ws"]:
        resp = await client.get(url, params={"token": t})
        assert resp.status == 401, url
    assert (await client.get("/api/v1/ws", params={"token": "made-up"})).status == 401
    ws = await client.ws_connect("/api/v1/ws", params={"token": await ticket(client)})
    await ws.send_json({"jsonrpc": "2.0", "id": 1, "method": "vergence.set",
                        "params": {"on": True}})  # fmt: skip
    assert (await ws.receive_json(timeout=5))["result"] == {"vergence": True}
    await ws.close()
    # A header works where headers can be set.
    resp = await client.get("/api/v1/cameras/right/snapshot", headers=AUTH)
    assert resp.status == 200


async def test_a_used_or_unknown_ticket_is_refused_even_where_reads_are_open(
    rig, make_client
) -> None:

    sup, ctl = rig
    client = await make_client(sup, ctl)
    resp = await client.get("/api/v1/cameras/left/snapshot")
    assert resp.status == 200  # open reads: no ticket needed
    resp = await client.post("/api/v1/auth/ticket", headers=AUTH)
    assert (await resp.json())["expires_in_s"] == 30.0
    t = await ticket(client, "cameras/left/snapshot")
    assert (await client.get("/api/v1/cameras/left/snapshot", params={"token": t})).status == 200
    assert (await client.get("/api/v1/cameras/left/snapshot", params={"token": t})).status == 401
    assert (await client.get("/api/v1/cameras/left/stream", params={"token": "x"})).status == 401


async def test_an_expired_ticket_is_refused(rig, make_client) -> None:
    sup, ctl = rig
    client = await make_client(sup, ctl, ticket_ttl_s=0.1)
    t = await ticket(client, "cameras/left/snapshot")
    await asyncio.sleep(0.2)
    assert (await client.get("/api/v1/cameras/left/snapshot", params={"token": t})).status == 401


def test_the_gripper_parallelogram_joins_the_stripes_ends() -> None:
    a = Blob(100, (10.0, 0.0), np.pi / 2, 20.0, 2.0, (0, 0, 1, 1), 1)
    b = Blob(100, (30.0, 0.0), -np.pi / 2, 20.0, 2.0, (0, 0, 1, 1), 2)  # opposite sense
    corners = parallelogram(a, b)
    assert np.allclose(corners, [[10, -10], [10, 10], [30, 10], [30, -10]])
