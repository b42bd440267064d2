"""The Movemaster EX emulator, byte for byte over a real pty."""

from __future__ import annotations

import asyncio
import contextlib
import math
import re
from collections.abc import AsyncIterator, Awaitable, Callable
from pathlib import Path

import numpy as np
import pytest
import pytest_asyncio
import serial_asyncio_fast

from server.sim.arm import GripperPose
from server.sim.clock import SimClock
from server.sim.emulators.movemaster import MovemasterEmulator

WHERE = re.compile(rb"^[+-]\d+\.\d(,[+-]\d+\.\d){4}\r\n$")


class Client:
    """A bare serial client: what a driver sees of the emulator, and nothing more."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.reader: asyncio.StreamReader | None = None
        self.writer: asyncio.StreamWriter | None = None

    async def open(self) -> None:
        self.reader, self.writer = await serial_asyncio_fast.open_serial_connection(
            url=self.path, baudrate=9600
        )

    def send(self, *commands: bytes) -> None:
        assert self.writer is not None
        self.writer.write(b"".join(c + b"\r" for c in commands))

    async def line(self, timeout: float = 2.0) -> bytes:
        assert self.reader is not None
        return await asyncio.wait_for(self.reader.readuntil(b"\r\n"), timeout)

    async def ask(self, *commands: bytes, timeout: float = 2.0) -> bytes:
        self.send(*commands)
        return await self.line(timeout)

    async def pending(self, wait: float = 0.15) -> bytes:
        """Whatever arrives within ``wait`` seconds (b"" when the device stays silent)."""
        assert self.reader is not None
        out = b""
        with contextlib.suppress(TimeoutError):
            while True:
                out += await asyncio.wait_for(self.reader.read(100), wait)
        return out

    async def where(self) -> np.ndarray:
        reply = await self.ask(b"WH")
        assert WHERE.match(reply), reply
        return np.array([float(v) for v in reply.decode().strip().split(",")])

    async def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self.writer.wait_closed(), 1.0)
        self.writer = self.reader = None


Rig = tuple[MovemasterEmulator, Client]
MakeRig = Callable[..., Awaitable[Rig]]


@pytest_asyncio.fixture
async def make(tmp_path: Path) -> AsyncIterator[MakeRig]:
    made: list[Rig] = []

    async def _make(time_scale: float = 0.0, home: bool = True, seed: int = 0) -> Rig:
        emu = MovemasterEmulator(SimClock(time_scale), seed)
        path = await emu.start(tmp_path / f"arm{len(made)}")
        client = Client(path)
        await client.open()
        made.append((emu, client))
        if home:
            assert await client.ask(b"NT", b"ER") == b"0\r\n"
        return emu, client

    yield _make
    for emu, client in made:
        await client.close()
        await emu.close()


async def test_nt_is_required_before_motion(make: MakeRig) -> None:
    emu, c = await make(home=False)
    assert await c.ask(b"ER") == b"0\r\n"
    start = await c.where()
    c.send(b"MP 300.0,0.0,100.0,0.0,0.0")
    assert await c.pending() == b""  # motion commands never answer
    assert await c.ask(b"ER") == b"2\r\n"
    assert "before NT" in emu.error_reason
    np.testing.assert_array_equal(await c.where(), start)
    # In error state even NT is ignored, until RS.
    assert await c.ask(b"NT", b"ER") == b"2\r\n"
    assert not emu.homed
    assert await c.ask(b"RS", b"ER") == b"0\r\n"
    assert await c.ask(b"NT", b"ER") == b"0\r\n"
    assert emu.homed
    assert await c.ask(b"MP 300.0,0.0,100.0,0.0,0.0", b"ER") == b"0\r\n"
    np.testing.assert_allclose(await c.where(), [300, 0, 100, 0, 0], atol=2.5)


async def test_wh_reports_signed_one_decimal_fields(make: MakeRig) -> None:
    emu, c = await make(seed=3)
    reply = await c.ask(b"WH")
    assert WHERE.match(reply), reply
    fields = reply.decode().strip().split(",")
    assert all(f[0] in "+-" and len(f.split(".")[1]) == 1 for f in fields)
    assert fields[1] == "+0.0"  # home is on the x axis; never "-0.0"
    expected = emu.reported_pose()
    values = [float(f) for f in fields]
    np.testing.assert_allclose(values[:3], expected[:3], atol=0.051)
    np.testing.assert_allclose(values[3:], np.degrees(expected[3:]), atol=0.051)
    np.testing.assert_allclose(values, [250, 0, 200, 0, 0], atol=2.5)
    # Lower case and CR LF framing are taken as well; the empty line is no command.
    seen = emu.commands_seen
    assert c.writer is not None
    c.writer.write(b"wh\r\n")
    assert WHERE.match(await c.line())
    await asyncio.sleep(0.05)
    assert emu.commands_seen == seen + 1


async def test_mp_dw_mj_move_the_arm(make: MakeRig) -> None:
    emu, c = await make(seed=5)
    assert await c.ask(b"MP 300.0,50.0,100.0,0.0,0.0", b"ER") == b"0\r\n"
    p = await c.where()
    np.testing.assert_allclose(p, [300, 50, 100, 0, 0], atol=2.5)
    assert p[0] != 300.0 or p[1] != 50.0  # quantised: the arm cannot sit exactly there
    # The true P differs from the report by the arm's unknown kinematic errors.
    true = emu.gripper_pose().position
    gap = float(np.linalg.norm(true - p[:3]))
    assert 0.2 < gap < 8.0
    # DW moves by an offset from where the arm reports itself.
    assert await c.ask(b"DW 10.0,-10.0,-20.0", b"ER") == b"0\r\n"
    q = await c.where()
    np.testing.assert_allclose(q[:3], p[:3] + np.array([10, -10, -20]), atol=2.5)
    # MJ turns the base by 10°: heading up by 10°, radius and height kept.
    assert await c.ask(b"MJ 10.0,0.0,0.0,0.0,0.0", b"ER") == b"0\r\n"
    m = await c.where()
    heading = math.degrees(math.atan2(m[1], m[0]) - math.atan2(q[1], q[0]))
    assert heading == pytest.approx(10.0, abs=0.5)
    assert math.hypot(m[0], m[1]) == pytest.approx(math.hypot(q[0], q[1]), abs=0.3)
    # Pitch and roll: given, or kept when MP leaves them out.
    assert await c.ask(b"MP 320.0,0.0,80.0,-30.0,45.0", b"ER") == b"0\r\n"
    np.testing.assert_allclose(await c.where(), [320, 0, 80, -30, 45], atol=2.5)
    assert await c.ask(b"MP 300.0,0.0,90.0", b"ER") == b"0\r\n"
    np.testing.assert_allclose(await c.where(), [300, 0, 90, -30, 45], atol=2.5)
    assert emu.gripper_pose().pitch == pytest.approx(math.radians(-30), abs=0.01)


async def test_er_and_wh_answer_only_after_the_motion(make: MakeRig) -> None:
    scale = 0.1
    emu, c = await make(time_scale=scale)
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    c.send(b"MP 400.0,-150.0,60.0,0.0,0.0", b"ER")
    await asyncio.sleep(0.03)
    await asyncio.sleep(0.3 * emu.last_motion_s * scale)
    # The world sees the arm on its way: neither at the start nor at the target.
    mid = emu.gripper_pose().position
    assert emu.moving
    assert np.linalg.norm(mid - [250, 0, 200]) > 10
    assert np.linalg.norm(mid - [400, -150, 60]) > 10
    assert await c.line() == b"0\r\n"
    elapsed = loop.time() - t0
    assert emu.last_motion_s > 1.0
    assert elapsed >= 0.95 * emu.last_motion_s * scale
    assert not emu.moving
    # WH queued behind a motion reports where that motion ended.
    t0 = loop.time()
    c.send(b"DW 0.0,60.0,40.0", b"WH")
    reply = await c.line()
    assert loop.time() - t0 >= 0.95 * emu.last_motion_s * scale
    np.testing.assert_allclose(
        [float(v) for v in reply.decode().split(",")[:3]], [400, -90, 100], atol=3.0
    )


async def test_speed_sets_the_duration(make: MakeRig) -> None:
    emu, c = await make()
    durations = []
    for level, target in ((9, b"350.0"), (0, b"250.0")):
        assert await c.ask(b"SP %d" % level, b"MP " + target + b",0.0,200.0,0.0,0.0", b"ER") == (
            b"0\r\n"
        )
        durations.append(emu.last_motion_s)
    assert durations[1] / durations[0] > 5  # SP 0 is a tenth of SP 9's joint speeds
    assert await c.ask(b"SP 12", b"ER") == b"2\r\n"


@pytest.mark.parametrize(
    ("command", "reason"),
    [
        (b"MP 300.0,0.0,5.0,0.0,0.0", "table clearance"),
        (b"MP 700.0,0.0,100.0,0.0,0.0", "workspace"),
        (b"MP -300.0,50.0,100.0,0.0,0.0", "heading"),
        (b"MJ 0.0,0.0,140.0", "elbow"),
        (b"DW 0.0,0.0,-400.0", "table clearance"),
        (b"GW 40.0", "jaw opening"),
        (b"XY 1,2", "unknown command"),
        (b"MP 1.0,2.0", "parameters"),
        (b"MP 300.0,abc,100.0", "bad number"),
    ],
)
async def test_refused_commands_set_error_2_and_do_not_move(
    make: MakeRig, command: bytes, reason: str
) -> None:
    emu, c = await make()
    start = await c.where()
    jaw = emu.jaw_opening_mm
    c.send(command)
    assert await c.ask(b"ER") == b"2\r\n"
    assert reason in emu.error_reason
    np.testing.assert_array_equal(await c.where(), start)
    assert emu.jaw_opening_mm == jaw
    # While in error state, motion is ignored; RS clears it and motion works again.
    assert await c.ask(b"MP 300.0,0.0,100.0,0.0,0.0", b"ER") == b"2\r\n"
    np.testing.assert_array_equal(await c.where(), start)
    assert await c.ask(b"RS", b"ER") == b"0\r\n"
    assert await c.ask(b"MP 300.0,0.0,100.0,0.0,0.0", b"ER") == b"0\r\n"
    np.testing.assert_allclose(await c.where(), [300, 0, 100, 0, 0], atol=2.5)


async def test_jaws_open_close_and_stop_on_an_object(make: MakeRig) -> None:
    scale = 0.1
    emu, c = await make(time_scale=scale, home=False)  # the gripper needs no NT
    assert emu.jaw_opening_mm == 32.0
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    assert await c.ask(b"GW 20.0", b"ER") == b"0\r\n"
    assert loop.time() - t0 >= 0.95 * (12.0 / 40.0) * scale  # 40 mm/s
    assert emu.jaw_opening_mm == pytest.approx(20.0)
    assert await c.ask(b"GC", b"ER") == b"0\r\n"
    assert emu.jaw_opening_mm == pytest.approx(0.0)
    assert await c.ask(b"GO", b"ER") == b"0\r\n"
    assert emu.jaw_opening_mm == pytest.approx(32.0)
    # An object between the jaws: the world says where closing jaws stop.
    calls: list[tuple[GripperPose, float]] = []

    def stop(pose: GripperPose, target: float) -> float:
        calls.append((pose, target))
        return 15.0

    emu.world.jaw_stop = stop  # the world says where closing jaws stop
    assert await c.ask(b"GC", b"ER") == b"0\r\n"
    assert emu.jaw_opening_mm == pytest.approx(15.0)
    assert calls and calls[0][1] == 0.0
    assert calls[0][0].opening_mm == pytest.approx(32.0)
    assert await c.ask(b"GW 10.0", b"ER") == b"0\r\n"
    assert emu.jaw_opening_mm == pytest.approx(15.0)
    n = len(calls)
    assert await c.ask(b"GW 25.0", b"ER") == b"0\r\n"  # opening: nothing to stop it
    assert emu.jaw_opening_mm == pytest.approx(25.0)
    assert len(calls) == n


async def test_halt_stops_at_once_and_discards_queued_motion(make: MakeRig) -> None:
    scale = 0.1
    emu, c = await make(time_scale=scale)
    loop = asyncio.get_running_loop()
    c.send(b"SP 2", b"MP 400.0,-150.0,60.0,0.0,0.0", b"MP 250.0,150.0,60.0,0.0,0.0")
    await asyncio.sleep(0.05)
    planned = emu.last_motion_s * scale
    assert emu.moving and planned > 0.3
    t0 = loop.time()
    c.send(b"HL", b"ER")
    assert await c.line() == b"1\r\n"
    assert loop.time() - t0 < 0.3 * planned
    assert not emu.moving
    stopped = await c.where()
    assert np.linalg.norm(stopped[:3] - [400, -150, 60]) > 20
    assert "halted" in emu.error_reason
    # The second MP was discarded, and motion stays ignored until RS.
    await asyncio.sleep(planned)
    np.testing.assert_array_equal(await c.where(), stopped)
    assert await c.ask(b"RS", b"ER") == b"0\r\n"
    np.testing.assert_array_equal(await c.where(), stopped)
    assert await c.ask(b"MP 300.0,0.0,100.0,0.0,0.0", b"ER", timeout=5) == b"0\r\n"
    np.testing.assert_allclose(await c.where(), [300, 0, 100, 0, 0], atol=2.5)


# -- fault switches ---------------------------------------------------------------------------


async def test_fault_no_answer_swallows_commands(make: MakeRig) -> None:
    emu, c = await make()
    start = await c.where()
    emu.faults.set("no_answer", count=1)
    c.send(b"WH")
    assert await c.pending() == b""
    assert WHERE.match(await c.ask(b"WH"))  # the count ran out
    emu.faults.set("no_answer", count=1)
    c.send(b"MP 300.0,0.0,100.0,0.0,0.0")  # swallowed: not executed
    assert await c.ask(b"ER") == b"0\r\n"
    np.testing.assert_array_equal(await c.where(), start)
    emu.faults.set("no_answer")  # until cleared
    c.send(b"ER", b"WH", b"ER")
    assert await c.pending() == b""
    emu.faults.clear()
    assert await c.ask(b"ER") == b"0\r\n"


async def test_fault_garbage_replies_noise_and_does_not_execute(make: MakeRig) -> None:
    emu, c = await make()
    start = await c.where()
    emu.faults.set("garbage", count=2)
    c.send(b"WH")
    noise = await c.pending()
    assert len(noise) == 7 and b"\r\n" not in noise
    c.send(b"MP 300.0,0.0,100.0,0.0,0.0")
    assert len(await c.pending()) == 7
    np.testing.assert_array_equal(await c.where(), start)
    assert await c.ask(b"ER") == b"0\r\n"


async def test_fault_delay_holds_the_reply_back(make: MakeRig) -> None:
    emu, c = await make()
    loop = asyncio.get_running_loop()
    emu.faults.set("delay", count=1, delay_s=0.3)
    t0 = loop.time()
    assert await c.ask(b"ER") == b"0\r\n"
    assert loop.time() - t0 >= 0.29
    t0 = loop.time()
    assert await c.ask(b"ER") == b"0\r\n"
    assert loop.time() - t0 < 0.2


async def test_fault_error_gives_the_units_error(make: MakeRig) -> None:
    emu, c = await make()
    start = await c.where()
    emu.faults.set("error", count=1)
    assert await c.ask(b"WH") == b"2\r\n"  # a query answers with the error code
    assert await c.ask(b"ER") == b"2\r\n"  # and the state stays until RS
    assert await c.ask(b"RS", b"ER") == b"0\r\n"
    emu.faults.set("error", count=1)
    c.send(b"MP 300.0,0.0,100.0,0.0,0.0")
    assert await c.pending() == b""  # a motion command gets no reply...
    assert await c.ask(b"ER") == b"2\r\n"  # ...but sets the error, and did not move
    np.testing.assert_array_equal(await c.where(), start)


async def test_fault_disconnect_with_count_power_cycles(make: MakeRig) -> None:
    emu, c = await make()
    assert await c.ask(b"MP 300.0,0.0,100.0,0.0,0.0", b"ER") == b"0\r\n"
    before = await c.where()
    emu.faults.set("disconnect", count=1)
    c.send(b"WH")
    with pytest.raises(Exception):  # noqa: B017 - EOF or an I/O error, as the OS reports it
        await c.line(timeout=1.0)
    await c.close()
    # Back at once, at the same path, as a freshly powered unit.
    await c.open()
    assert await c.ask(b"ER") == b"0\r\n"
    assert not emu.homed
    np.testing.assert_array_equal(await c.where(), before)  # it did not move
    assert await c.ask(b"MP 320.0,0.0,100.0,0.0,0.0", b"ER") == b"2\r\n"
    assert await c.ask(b"RS", b"NT", b"ER") == b"0\r\n"
    assert await c.ask(b"MP 320.0,0.0,100.0,0.0,0.0", b"ER") == b"0\r\n"


async def test_fault_disconnect_until_cleared_stays_away(make: MakeRig) -> None:
    emu, c = await make()
    emu.faults.set("disconnect")
    c.send(b"ER")
    with pytest.raises(Exception):  # noqa: B017 - EOF or an I/O error
        await c.line(timeout=1.0)
    await c.close()
    # Away for as long as the switch is set. (Not probed by opening the path: the stale
    # link's pts number may already belong to another process's pty.)
    assert emu._link is not None
    for _ in range(3):
        await asyncio.sleep(0.1)
        assert not emu._link.is_open
    emu.faults.clear()
    await asyncio.sleep(0.1)  # the unit polls its switch every 50 ms
    await c.open()
    assert await c.ask(b"ER") == b"0\r\n"
    assert not emu.homed
    assert await c.ask(b"MP 320.0,0.0,100.0,0.0,0.0", b"ER") == b"2\r\n"
