"""``graspd sim`` as a process: ptys, MJPEG cameras, the control API, a clean stop."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import aiohttp
import cv2
import numpy as np
import pytest
import serial

from server.sim.mjpeg import FrameProducer
from server.simserve.service import SimService

pytestmark = pytest.mark.slow  # `make test-fast` leaves this file out

ROOT = Path(__file__).resolve().parents[1]
START_TIMEOUT_S = 15.0
PORT_KEYS = {"ptu_left", "ptu_right", "stand", "arm", "camera_left", "camera_right", "control"}


class Sim:
    def __init__(self, proc: subprocess.Popen[bytes], ports_json: Path, ports: dict[str, str]):
        self.proc = proc
        self.ports_json = ports_json
        self.ports = ports
        self.control = ports["control"]

    def request(
        self, method: str, path: str, body: Any = None, raw: bytes | None = None
    ) -> tuple[int, Any]:
        data = raw if raw is not None else None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.control + path, data=data, method=method)
        if data is not None:
            req.add_header("Content-Type", "application/json")
        try:
            with urllib.request.urlopen(req, timeout=5) as resp:
                return resp.status, _decode(resp.read(), resp.headers.get_content_type())
        except urllib.error.HTTPError as e:
            return e.code, _decode(e.read(), e.headers.get_content_type())

    def get(self, path: str) -> Any:
        status, data = self.request("GET", path)
        assert status == 200, data
        return data

    def post(self, path: str, body: Any) -> Any:
        status, data = self.request("POST", path, body)
        assert status == 200, data
        return data

    def stop(self) -> int:
        self.proc.send_signal(signal.SIGTERM)
        return self.proc.wait(timeout=10)


def jpeg_image(jpeg: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_UNCHANGED)
    assert img is not None, "not a JPEG"
    return img


def _decode(body: bytes, content_type: str) -> Any:
    return json.loads(body) if content_type == "application/json" else body


def start_sim(tmp: Path) -> Sim:
    ports_json = tmp / "ports.json"
    cmd = [
        sys.executable,
        "-c",
        "import sys; from server.simserve.cli import cli_main; sys.exit(cli_main(sys.argv[1:]))",
        "--ports-json",
        str(ports_json),
        "--workdir",
        str(tmp / "ptys"),
        "--seed",
        "3",
        "--time-scale",
        "0.1",  # NT and PTU moves ten times faster
        "--log-level",
        "warning",
    ]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + START_TIMEOUT_S
    while not ports_json.exists():
        if proc.poll() is not None:
            _, err = proc.communicate()
            raise AssertionError(f"sim exited {proc.returncode}: {err.decode()}")
        if time.monotonic() > deadline:
            proc.kill()
            raise AssertionError("no ports file")
        time.sleep(0.05)
    return Sim(proc, ports_json, json.loads(ports_json.read_text()))


@pytest.fixture(scope="module")
def sim(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Sim]:
    s = start_sim(tmp_path_factory.mktemp("sim"))
    try:
        yield s
    finally:
        if s.proc.poll() is None:
            s.proc.send_signal(signal.SIGTERM)
            try:
                s.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                s.proc.kill()
        assert s.proc.stdout is not None and s.proc.stderr is not None
        s.proc.stdout.close()
        s.proc.stderr.close()


@contextlib.contextmanager
def port(path: str) -> Iterator[serial.Serial]:
    # The emulators' ptys run 8N1 whatever the real device's framing (see docs/rig.md).
    with serial.Serial(path, 9600, bytesize=8, parity="N", stopbits=1, timeout=2) as ser:
        ser.reset_input_buffer()
        yield ser


def read_for(ser: serial.Serial, seconds: float) -> bytes:
    ser.timeout = seconds
    data = ser.read(4096)
    ser.timeout = 2
    return data


# -- the ports file and the serial emulators ---------------------------------------------------


def test_ports_file(sim: Sim) -> None:
    assert set(sim.ports) == PORT_KEYS
    for key in ("ptu_left", "ptu_right", "stand", "arm"):
        p = Path(sim.ports[key])
        assert p.is_symlink() and os.readlink(p).startswith("/dev/pts/")
    assert urlsplit(sim.control).hostname == "127.0.0.1"
    for side in ("left", "right"):
        assert sim.ports[f"camera_{side}"] == f"{sim.control}/camera/{side}/stream"
    assert sim.get("/")["ports"] == sim.ports


@pytest.mark.parametrize("key", ["ptu_left", "ptu_right"])
def test_ptu(sim: Sim, key: str) -> None:
    with port(sim.ports[key]) as ser:
        ser.write(b"PR ")
        # echo on by default: the command comes back at the start of the line
        assert ser.read_until(b"\r\n") == b"PR * 185.1428 seconds arc per position\r\n"


def test_stand(sim: Sim) -> None:
    with port(sim.ports["stand"]) as ser:
        ser.write(b"@07\r")
        assert ser.read(1) == b"0"


def test_arm(sim: Sim) -> None:
    with port(sim.ports["arm"]) as ser:
        ser.write(b"NT\r")  # no reply; WH answers once the homing has finished
        ser.write(b"WH\r")
        line = ser.read_until(b"\r\n")
    m = re.fullmatch(
        rb"([+-]\d+\.\d),([+-]\d+\.\d),([+-]\d+\.\d),([+-]\d+\.\d),([+-]\d+\.\d)\r\n", line
    )
    assert m, line
    x, y, z, _, _ = (float(v) for v in m.groups())
    assert abs(x - 250) < 5 and abs(y) < 5 and abs(z - 200) < 5  # the home pose


# -- cameras -------------------------------------------------------------------------------------


def _read_part(f: Any, boundary: bytes) -> bytes:
    line = f.readline()
    while line in (b"\r\n", b"\n"):
        line = f.readline()
    assert line.rstrip(b"\r\n") == b"--" + boundary, line
    headers = {}
    while (line := f.readline().rstrip(b"\r\n")) != b"":
        k, _, v = line.partition(b":")
        headers[k.strip().lower()] = v.strip()
    assert headers[b"content-type"] == b"image/jpeg"
    data: bytes = f.read(int(headers[b"content-length"]))
    return data


@pytest.mark.parametrize("side", ["left", "right"])
def test_stream_raw(sim: Sim, side: str) -> None:
    url = urlsplit(sim.ports[f"camera_{side}"])
    assert url.hostname is not None and url.port is not None
    with socket.create_connection((url.hostname, url.port), timeout=5) as sock:
        # HTTP/1.0: no chunked transfer coding, the body is the multipart stream itself
        sock.sendall(f"GET {url.path} HTTP/1.0\r\nHost: {url.netloc}\r\n\r\n".encode())
        f = sock.makefile("rb")
        assert f.readline().split()[1] == b"200"
        headers = {}
        while (line := f.readline().rstrip(b"\r\n")) != b"":
            k, _, v = line.partition(b":")
            headers[k.strip().lower()] = v.strip()
        ctype = headers[b"content-type"]
        assert ctype.startswith(b"multipart/x-mixed-replace")
        boundary = re.search(rb"boundary=([^;\s]+)", ctype)
        assert boundary
        frames = [_read_part(f, boundary.group(1)) for _ in range(2)]
    for jpeg in frames:
        assert jpeg[:2] == b"\xff\xd8" and jpeg[-2:] == b"\xff\xd9"
        img = jpeg_image(jpeg)
        assert img.shape == (576, 768)
    assert frames[0] != frames[1]  # fresh renders (the sensor noise differs)


@pytest.mark.parametrize("side", ["left", "right"])
def test_stream_opencv(sim: Sim, side: str) -> None:
    params = [cv2.CAP_PROP_OPEN_TIMEOUT_MSEC, 5000, cv2.CAP_PROP_READ_TIMEOUT_MSEC, 5000]
    cap = cv2.VideoCapture(sim.ports[f"camera_{side}"], cv2.CAP_FFMPEG, params)
    try:
        assert cap.isOpened()
        assert cap.getBackendName() == "FFMPEG"
        for _ in range(3):
            ok, img = cap.read()
            assert ok and img.shape[:2] == (576, 768)
    finally:
        cap.release()


def test_snapshot(sim: Sim) -> None:
    status, jpeg = sim.request("GET", "/camera/left/snapshot")
    assert status == 200
    img = jpeg_image(jpeg)
    assert img.shape == (576, 768) and img.std() > 1


# -- the control API ---------------------------------------------------------------------------


def test_truth_shape(sim: Sim) -> None:
    t = sim.get("/api/v1/sim/truth")
    assert set(t) >= {"gripper", "object", "cameras", "stand", "ptu"}
    assert len(t["gripper"]["position_mm"]) == 3
    assert set(t["cameras"]) == {"left", "right"}
    for cam in t["cameras"].values():
        assert len(cam["centre_mm"]) == 3 and np.array(cam["rotation"]).shape == (3, 3)
    assert len(t["stand"]["axes_mm"]) == 3
    assert len(t["ptu"]["left"]) == 2


def test_place_object(sim: Sim) -> None:
    sim.post("/api/v1/sim/object", {"x": 320.0, "y": -15.0, "z": 25.0, "shape": "box"})
    obj = sim.get("/api/v1/sim/truth")["object"]
    assert obj["base_mm"] == pytest.approx([320.0, -15.0, 25.0], abs=0.01)  # settled on its post
    assert obj["shape"] == "box"
    sim.post("/api/v1/sim/object", {"x": 300, "y": 0, "z": 40})
    assert sim.get("/api/v1/sim/truth")["object"]["shape"] == "cylinder"


def test_stand_pose(sim: Sim) -> None:
    st = sim.post("/api/v1/sim/stand", {"x_mm": 400.0, "y_mm": 5.0, "yaw_deg": 2.0})["stand"]
    assert st["x_mm"] == 400.0 and st["y_mm"] == 5.0
    assert st["yaw_rad"] == pytest.approx(math.radians(2.0))
    cams = sim.get("/api/v1/sim/truth")["cameras"]
    sim.post("/api/v1/sim/stand", {"base_height_mm": 450.0})
    assert sim.get("/api/v1/sim/truth")["cameras"]["left"]["centre_mm"][2] == pytest.approx(
        cams["left"]["centre_mm"][2] + 50.0
    )


def test_stand_axes_behind_the_controllers_back(sim: Sim) -> None:
    with port(sim.ports["stand"]) as ser:
        ser.write(b"@07\r")
        assert ser.read(1) == b"0"
        ser.write(b"@0P\r")
        before = ser.read(19)
        assert re.fullmatch(rb"0[0-9A-F]{18}", before)
        st = sim.post(
            "/api/v1/sim/stand", {"left_mm": 150.0, "right_mm": 80.0, "height_mm": 320.0}
        )["stand"]
        assert st["axes_mm"] == pytest.approx([150.0, 80.0, 320.0])
        ser.write(b"@0P\r")
        assert ser.read(19) == before  # a stepper controller cannot see it


def test_bump(sim: Sim) -> None:
    before = sim.get("/api/v1/sim/truth")["ptu"]["left"]
    res = sim.post("/api/v1/sim/ptu/left/bump", {"pan_deg": 2.0, "tilt_deg": -1.0})
    after = sim.get("/api/v1/sim/truth")["ptu"]["left"]
    assert after[0] - before[0] == pytest.approx(math.radians(2.0), abs=1e-9)
    assert after[1] - before[1] == pytest.approx(math.radians(-1.0), abs=1e-9)
    assert res["ptu"]["pan_deg"] == pytest.approx(math.degrees(after[0]))


def test_serial_faults(sim: Sim) -> None:
    with port(sim.ports["ptu_left"]) as ser:
        faults = sim.post(
            "/api/v1/sim/faults", {"device": "ptu_left", "mode": "no_answer", "count": 1}
        )
        assert faults["faults"]["ptu_left"] == {"mode": "no_answer", "count": 1, "delay_s": 1.0}
        ser.write(b"PR ")
        assert read_for(ser, 0.5) == b""  # swallowed
        ser.write(b"PR ")  # the count is spent
        assert b"185.1428" in ser.read_until(b"\r\n")

        sim.post("/api/v1/sim/faults", {"device": "ptu_left", "mode": "garbage"})
        ser.write(b"PR ")
        junk = read_for(ser, 0.5)
        assert junk and b"185.1428" not in junk
        assert sim.get("/api/v1/sim/faults")["faults"]["ptu_left"]["mode"] == "garbage"

        cleared = sim.request("DELETE", "/api/v1/sim/faults")[1]["faults"]
        assert all(v is None for v in cleared.values())
        ser.reset_input_buffer()
        ser.write(b"PR ")
        assert ser.read_until(b"\r\n").endswith(b"185.1428 seconds arc per position\r\n")


def test_camera_fault_sends_nothing(sim: Sim) -> None:
    sim.post("/api/v1/sim/faults", {"device": "camera_right", "mode": "no_frames"})
    try:
        status, err = sim.request("GET", "/camera/right/snapshot")
        assert status == 503 and err["error"]["code"] == "no_frame"
    finally:
        sim.request("DELETE", "/api/v1/sim/faults")
    assert sim.request("GET", "/camera/right/snapshot")[0] == 200


BAD = [
    ("POST", "/api/v1/sim/object", None, b"{not json", 400),
    ("POST", "/api/v1/sim/object", [1, 2, 3], None, 400),
    ("POST", "/api/v1/sim/object", {"x": 1, "y": 2}, None, 422),
    ("POST", "/api/v1/sim/object", {"x": "a", "y": 2, "z": 3}, None, 422),
    ("POST", "/api/v1/sim/object", {"x": 1, "y": 2, "z": 3, "shape": "sphere"}, None, 422),
    ("POST", "/api/v1/sim/object", {"x": 1, "y": 2, "z": 3, "colour": "red"}, None, 422),
    ("POST", "/api/v1/sim/object", {"x": 1e9, "y": 2, "z": 3}, None, 422),
    ("POST", "/api/v1/sim/stand", {}, None, 422),
    ("POST", "/api/v1/sim/stand", {"left_mm": 400}, None, 422),
    ("POST", "/api/v1/sim/stand", {"x_mm": 100, "left_mm": -1}, None, 422),  # nothing half-done
    ("POST", "/api/v1/sim/stand", {"yaw_deg": True}, None, 422),
    ("POST", "/api/v1/sim/ptu/middle/bump", {"pan_deg": 1}, None, 404),
    ("POST", "/api/v1/sim/ptu/left/bump", {}, None, 422),
    ("POST", "/api/v1/sim/ptu/left/bump", {"pan_deg": "1"}, None, 422),
    ("POST", "/api/v1/sim/faults", {"device": "ptu_left", "mode": "black"}, None, 422),
    ("POST", "/api/v1/sim/faults", {"device": "camera_left", "mode": "garbage"}, None, 422),
    ("POST", "/api/v1/sim/faults", {"device": "laser", "mode": "garbage"}, None, 422),
    ("POST", "/api/v1/sim/faults", {"device": "arm", "mode": "delay", "count": 0}, None, 422),
    ("POST", "/api/v1/sim/faults", {"device": "arm", "mode": "delay", "delay_s": -1}, None, 422),
    ("GET", "/camera/middle/stream", None, None, 404),
    ("GET", "/nowhere", None, None, 404),
    ("PUT", "/api/v1/sim/truth", None, None, 405),
]


def test_bad_input_changes_nothing(sim: Sim) -> None:
    truth, faults = sim.get("/api/v1/sim/truth"), sim.get("/api/v1/sim/faults")
    for method, path, body, raw, expected in BAD:
        status, data = sim.request(method, path, body, raw)
        assert status == expected, (method, path, body, raw, status, data)
        assert set(data) == {"error"}, data
        assert isinstance(data["error"]["code"], str) and data["error"]["message"]
    assert sim.get("/api/v1/sim/truth") == truth
    assert sim.get("/api/v1/sim/faults") == faults


def test_a_cross_origin_text_plain_post_sets_no_fault(sim: Sim) -> None:
    # What a page on another origin can send without a CORS preflight: a "simple" request.
    body = json.dumps({"device": "arm", "mode": "no_answer"}).encode()
    req = urllib.request.Request(
        sim.control + "/api/v1/sim/faults",
        data=body,
        method="POST",
        headers={"Content-Type": "text/plain", "Origin": "http://evil.example"},
    )
    with pytest.raises(urllib.error.HTTPError) as e:
        urllib.request.urlopen(req, timeout=5)
    assert e.value.code == 415
    assert json.loads(e.value.read())["error"]["code"] == "unsupported_media_type"
    assert sim.get("/api/v1/sim/faults")["faults"]["arm"] is None


def test_the_control_api_is_the_daemons_sim_endpoints() -> None:
    from server.api.app import registry
    from server.api.endpoints_sim import ENDPOINTS
    from server.simserve.service import SimService

    app = SimService().make_app()
    served = {
        (r.method, r.resource.canonical)
        for r in app.router.routes()
        if r.resource is not None and r.resource.canonical.startswith("/api/")
    }
    daemon = {e.method: e for e in registry()}
    assert len(served) == len(ENDPOINTS)
    for e in ENDPOINTS:
        assert daemon[e.method] is e  # the very objects the daemon serves
        assert e.verb in {verb for verb, _ in served}


@pytest.mark.parametrize("host", ["0.0.0.0", "192.0.2.1", "example.com"])
def test_binding_beyond_loopback_needs_allow_remote(host: str) -> None:
    from server.simserve.cli import cli_main

    assert cli_main(["--host", host, "--ports-json", ""]) == 2


# -- stopping ----------------------------------------------------------------------------------


def test_sigterm_exits_cleanly(tmp_path: Path) -> None:
    s = start_sim(tmp_path)
    ptys = [Path(s.ports[k]) for k in ("ptu_left", "ptu_right", "stand", "arm")]
    assert all(p.is_symlink() for p in ptys)
    # an open stream must not hold the shutdown up
    viewer = urllib.request.urlopen(s.ports["camera_left"], timeout=5)
    viewer.read(100)
    t0 = time.monotonic()
    assert s.stop() == 0
    assert time.monotonic() - t0 < 5
    viewer.close()
    assert not any(p.exists() or p.is_symlink() for p in ptys)
    assert not s.ports_json.exists()  # its presence means "sim running"
    out, err = s.proc.communicate()
    assert b"Traceback" not in err, err.decode()
    assert json.loads(out.decode().splitlines()[0]) == s.ports


# -- in process: the frame producer and the service --------------------------------------------


async def test_producer_renders_once_per_frame_for_all_viewers() -> None:
    renders = 0

    def source() -> np.ndarray:
        nonlocal renders
        renders += 1
        return np.full((48, 64), renders % 256, np.uint8)

    loop = asyncio.get_running_loop()
    producer = FrameProducer("fake", source, fps=50)
    producer.start()

    async def viewer(pause_s: float) -> list[int]:
        seqs: list[int] = []
        async with producer.watching():
            seq = producer.seq
            end = loop.time() + 0.6
            while loop.time() < end:
                frame = await producer.next_part(seq)
                assert frame is not None
                seq = frame.seq
                seqs.append(seq)
                await asyncio.sleep(pause_s)
        return seqs

    try:
        await asyncio.sleep(0.1)
        assert renders == 0  # nobody watching: nothing rendered
        fast, also_fast, slow = await asyncio.gather(viewer(0), viewer(0), viewer(0.1))
        assert renders <= 0.6 * 50 + 3  # the rate cap, however many viewers
        assert len(fast) >= 0.6 * 50 * 0.6
        assert abs(len(fast) - len(also_fast)) <= 1
        # a slow viewer misses frames without holding anyone up
        assert len(slow) <= 8 and max(b - a for a, b in itertools.pairwise(slow)) > 1
        idle = renders
        await asyncio.sleep(0.15)
        assert renders - idle <= 1  # at most the one in flight when the viewers left
    finally:
        await producer.close()


async def test_producer_sends_nothing_without_frames() -> None:
    producer = FrameProducer("dead", lambda: None, fps=50)
    producer.start()
    try:
        async with producer.watching():
            with pytest.raises(TimeoutError):
                await asyncio.wait_for(producer.next_part(0), 0.3)
    finally:
        await producer.close()


async def test_service_in_process() -> None:
    service = SimService(time_scale=0)
    ports = await service.start()
    workdir = service.workdir
    assert workdir is not None and workdir.is_dir()
    try:
        async with aiohttp.ClientSession() as http:
            async with http.get(ports["control"] + "/camera/right/snapshot") as resp:
                assert resp.status == 200 and resp.content_type == "image/jpeg"
                jpeg = await resp.read()
            async with http.post(ports["control"] + "/api/v1/sim/object", json={"x": 1}) as resp:
                assert resp.status == 422
                assert (await resp.json())["error"]["code"] == "missing_field"
        img = jpeg_image(jpeg)
        assert img.shape == (576, 768)
    finally:
        await service.close()
    assert not workdir.exists()  # the temp folder it made, ptys and all
