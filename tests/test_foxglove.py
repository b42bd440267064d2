"""The live Foxglove server: a websocket client (a minimal one, on aiohttp) sees the
recorder's channels advertised, gets a JPEG on /camera/left, the rig's frames on /tf and a
grasp's repetitions as they happen; nothing it sends moves the rig."""

from __future__ import annotations

import asyncio
import base64
import json
import struct
from collections import defaultdict
from pathlib import Path
from typing import Any

import aiohttp
import cv2
import numpy as np
import pytest
from rig_support import embedded_daemon, fast_config

from server.cli import main
from server.devices.arm.base import ArmBase
from server.foxglove import FoxgloveService
from server.recording import CHANNELS

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01  # server → client opcode; then subscription id (u32), log time (u64)


class Client:
    """Just enough of Foxglove's websocket protocol to subscribe and read messages."""

    def __init__(self, ws: aiohttp.ClientWebSocketResponse) -> None:
        self.ws = ws
        self.info: dict[str, Any] = {}
        self.channels: dict[str, dict[str, Any]] = {}
        self.messages: dict[str, list[Any]] = defaultdict(list)
        self._topics: dict[int, str] = {}

    async def handshake(self) -> None:
        while not self.channels:
            msg = json.loads(await self.ws.receive_str(timeout=10))
            if msg["op"] == "serverInfo":
                self.info = msg
            elif msg["op"] == "advertise":
                self.channels = {c["topic"]: c for c in msg["channels"]}

    async def subscribe(self, *topics: str) -> None:
        subs = []
        for topic in topics:
            sub = len(self._topics) + 1
            self._topics[sub] = topic
            subs.append({"id": sub, "channelId": self.channels[topic]["id"]})
        await self.ws.send_json({"op": "subscribe", "subscriptions": subs})

    async def until(self, done: Any, timeout: float = 20.0) -> None:
        """Reads messages until ``done(self)`` holds."""
        async with asyncio.timeout(timeout):
            while not done(self):
                msg = await self.ws.receive()
                if msg.type == aiohttp.WSMsgType.BINARY and msg.data[0] == MESSAGE_DATA:
                    sub, _ = struct.unpack_from("<IQ", msg.data, 1)
                    self.messages[self._topics[sub]].append(json.loads(msg.data[13:]))
                elif msg.type in (aiohttp.WSMsgType.CLOSE, aiohttp.WSMsgType.CLOSED):
                    raise AssertionError("the server closed the connection")


@pytest.fixture
async def live(request):
    cfg = fast_config()
    # Still, unless the test moves it: vergence would move the heads by itself.
    cfg.control.vergence_at_start = getattr(request, "param", True)
    async with embedded_daemon(cfg) as (sup, ctl):
        service = FoxgloveService(sup, ctl, "127.0.0.1", 0)
        await service.start()
        try:
            yield sup, ctl, service
        finally:
            await service.close()


def _jpeg(message: dict[str, Any]) -> np.ndarray:
    data = base64.b64decode(message["data"])
    assert data[:2] == b"\xff\xd8"  # a JPEG's start-of-image marker
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)


async def test_a_client_sees_the_channels_and_gets_a_jpeg_and_the_rigs_frames(live) -> None:
    sup, ctl, service = live
    async with (
        aiohttp.ClientSession() as session,
        session.ws_connect(f"ws://127.0.0.1:{service.port}", protocols=[SUBPROTOCOL]) as ws,
    ):
        assert ws.protocol == SUBPROTOCOL
        client = Client(ws)
        await client.handshake()
        assert client.info["capabilities"] == []  # read-only: no publishing, no services
        # The recorder's channels, one definition: same topics, schema names and schemas.
        assert {t: c["schemaName"] for t, c in client.channels.items()} == {
            c.topic: c.schema_name for c in CHANNELS
        }
        spec = {c.topic: c for c in CHANNELS}
        for topic, channel in client.channels.items():
            assert channel["encoding"] == "json" and channel["schemaEncoding"] == "jsonschema"
            assert json.loads(channel["schema"]) == json.loads(spec[topic].schema_data())

        await client.subscribe("/camera/left", "/tf", "/devices/state")
        await client.until(
            lambda c: (
                c.messages["/camera/left"]
                and {"camera_left", "gripper"} <= {m["child_frame_id"] for m in c.messages["/tf"]}
                and {m["device"] for m in c.messages["/devices/state"]} == set(sup.devices)
            )
        )
        frame = client.messages["/camera/left"][0]
        assert frame["frame_id"] == "camera_left" and frame["format"] == "jpeg"
        assert _jpeg(frame).shape == (576, 768)
        tf = next(m for m in client.messages["/tf"] if m["child_frame_id"] == "camera_left")
        assert tf["parent_frame_id"] == "head_left"
        assert set(tf["rotation"]) == {"x", "y", "z", "w"}
        # The SDK's subscribe callback reached the loop; the right camera, unwatched, costs
        # nothing.
        assert service.subscribers["/camera/left"] == 1
        assert service.subscribers["/camera/right"] == 0

        # A grasp as it happens: its repetitions and its outcome on their channels.
        await client.subscribe("/grasp/repetition", "/grasp/outcome", "/scene")
        record = ctl.start_grasp()
        await asyncio.wait_for(ctl.wait(record.id), 60)
        await client.until(lambda c: c.messages["/grasp/outcome"])
        reps = client.messages["/grasp/repetition"]
        assert [r["repetition"] for r in reps] == list(range(1, len(record.repetitions) + 1))
        assert client.messages["/grasp/outcome"][0]["id"] == record.id
        await client.until(
            lambda c: any(e["id"] == "estimate" and e["spheres"] for m in c.messages["/scene"]
                          for e in m["entities"])
        )  # fmt: skip


@pytest.mark.parametrize("live", [False], indirect=True)
async def test_nothing_a_client_sends_moves_the_rig(live) -> None:
    sup, _, service = live
    arm = sup.devices["arm"]
    assert isinstance(arm, ArmBase)
    before = arm.pose()
    states: list[Any] = []
    sup.bus.subscribe(states.append)
    async with (
        aiohttp.ClientSession() as session,
        session.ws_connect(f"ws://127.0.0.1:{service.port}", protocols=[SUBPROTOCOL]) as ws,
    ):
        client = Client(ws)
        await client.handshake()
        # A client channel and a message on it, a service call, parameters: all refused.
        await ws.send_json(
            {"op": "advertise", "channels": [{"id": 7, "topic": "/arm/move", "encoding": "json",
                                              "schemaName": "x"}]}
        )  # fmt: skip
        await ws.send_bytes(struct.pack("<BI", 0x01, 7) + b'{"dx_mm": 50}')
        await ws.send_json({"op": "setParameters", "parameters": [{"name": "k_x", "value": 2}]})
        await ws.send_bytes(struct.pack("<BIII", 0x02, 1, 1, 4) + b"json" + b"{}")
        await asyncio.sleep(1.0)
    assert arm.pose() == before
    assert not [e for e in states if e.state.value == "moving"]


def test_foxglove_binds_only_where_the_api_may(tmp_path: Path, capsys) -> None:
    cfg = tmp_path / "c.toml"
    cfg.write_text('[foxglove]\nenabled = true\nhost = "0.0.0.0"\n')
    assert main(["serve", "--config", str(cfg)]) == 2
    assert "refusing to serve Foxglove on '0.0.0.0'" in capsys.readouterr().err
    cfg.write_text("[foxglove]\nenabled = true\nport = 70000\n")
    assert main(["serve", "--config", str(cfg)]) == 2
    assert "port must be 0-65535" in capsys.readouterr().err
    cfg.write_text("[foxglove]\nenabeld = true\n")
    assert main(["serve", "--config", str(cfg)]) == 2
    assert "did you mean 'enabled'" in capsys.readouterr().err
