"""The web dashboard in Debian's Chromium, driven by Playwright, against a live
`graspd serve` on the simulated rig: it loads clean, the cameras stream, a jog moves a
pan-tilt unit, a grasp completes and is plotted, the E-stop halts a moving arm within
200 ms, the token survives a reload and a wrong one gets a clear 401, and the layout holds
at tablet width. Takes the 1280 x 800 screenshot (docs/dashboard.png with GRASPD_SCREENSHOT).

One daemon and one browser serve the whole module; the tests run in file order.
"""

from __future__ import annotations

import http.client
import json
import math
import os
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from web_support import CHROMIUM, CHROMIUM_ARGS, CONFIG, ROOT, TOKEN, free_port, stop

# docs/dashboard.png (shown in the README) is rewritten only on request, so that a test run
# leaves the tree clean: GRASPD_SCREENSHOT=docs/dashboard.png make test
SCREENSHOT_ENV = "GRASPD_SCREENSHOT"
ESTOP_BUDGET_S = 0.2
POLL_PAUSE_S = (0.01, 0.004)
"""Between two polls of the state and of the truth: fine enough to time a halt, light
enough on the daemon (which also runs the simulated rig) not to slow it down."""

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(
        not CHROMIUM.exists(),
        reason="Debian's Chromium (/usr/bin/chromium) is not installed: "
        "apt-get install -y chromium",
    ),
]


# -- the daemon ------------------------------------------------------------------------------


@dataclass
class Daemon:
    proc: subprocess.Popen[bytes]
    port: int
    log: Path

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def call(self, verb: str, path: str, body: dict[str, Any] | None = None) -> tuple[int, Any]:
        data = None if body is None else json.dumps(body).encode()
        headers = {"Authorization": f"Bearer {TOKEN}", "Content-Type": "application/json"}
        req = urllib.request.Request(
            f"{self.url}/api/v1/{path}", data=data, headers=headers, method=verb
        )
        try:
            with urllib.request.urlopen(req, timeout=30) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read())

    def get(self, path: str) -> Any:
        status, body = self.call("GET", path)
        assert status == 200, (path, status, body)
        return body

    def post(self, path: str, body: dict[str, Any] | None = None) -> Any:
        status, data = self.call("POST", path, body or {})
        assert status < 300, (path, status, data)
        return data

    def tail(self) -> str:
        return self.log.read_text(errors="replace")[-3000:]


def until(cond: Callable[[], Any], timeout: float, what: str, daemon: Daemon | None = None) -> Any:
    deadline = time.monotonic() + timeout
    while True:
        value = cond()
        if value:
            return value
        if daemon is not None:
            assert daemon.proc.poll() is None, f"graspd serve exited:\n{daemon.tail()}"
        if time.monotonic() > deadline:
            extra = f"\n{daemon.tail()}" if daemon is not None else ""
            raise AssertionError(f"{what}: not within {timeout} s{extra}")
        time.sleep(0.05)


def ready(daemon: Daemon) -> bool:
    try:
        state = daemon.get("state")
    except (OSError, AssertionError):
        return False
    cams = [d for d in state["devices"].values() if d["kind"] == "camera"]
    return bool(state["ready"]) and all(c["frames"]["seq"] > 0 for c in cams)


@pytest.fixture(scope="module")
def daemon(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Daemon]:
    yield from serve(tmp_path_factory.mktemp("web"), CONFIG)


def serve(tmp: Path, config_text: str) -> Iterator[Daemon]:
    """``graspd serve`` on the simulated rig in ``tmp``, until the rig is ready; stopped
    when the generator closes."""
    config = tmp / "sim.toml"
    config.write_text(config_text)
    log = tmp / "graspd.log"
    port = free_port()
    cmd = [sys.executable, "-m", "server", "serve", "--log-level", "warning", "--config",
           str(config), "--port", str(port), "--token", TOKEN, "--viz-port", "0"]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with log.open("wb") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, cwd=tmp, env=env)
    d = Daemon(proc, port, log)
    try:
        until(lambda: ready(d), 60, "the rig ready", d)
        yield d
    finally:
        stop(proc)


# -- the browser ------------------------------------------------------------------------------


@dataclass
class Browser:
    page: Any
    errors: list[str] = field(default_factory=list)


@pytest.fixture(scope="module")
def browser(daemon: Daemon, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Browser]:
    sync_api = pytest.importorskip("playwright.sync_api")
    profile = tmp_path_factory.mktemp("chromium-profile")
    with sync_api.sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            str(profile),
            executable_path=str(CHROMIUM),
            args=CHROMIUM_ARGS,
            headless=True,
            viewport={"width": 1280, "height": 800},
        )
        try:
            page = context.pages[0] if context.pages else context.new_page()
            b = Browser(page)
            page.on(
                "console",
                lambda m: b.errors.append(f"console: {m.text}") if m.type == "error" else None,
            )
            page.on("pageerror", lambda e: b.errors.append(f"page error: {e}"))
            page.set_default_timeout(15000)
            page.goto(daemon.url + "/")
            # First visit: the login dialog asks for the token.
            page.wait_for_selector("#login[open]")
            page.fill("#login-token", TOKEN)
            page.click("#login-submit")
            page.wait_for_selector("#who.authed")
            page.wait_for_selector("#link.ok")
            yield b
        finally:
            context.close()


def frame_digest(page: Any, side: str) -> list[float]:
    """A coarse fingerprint of what the camera <img> shows now."""
    return page.evaluate(
        """(side) => {
            const img = document.querySelector(`#cam-${side}`);
            const c = document.createElement("canvas");
            c.width = 96; c.height = 72;
            const ctx = c.getContext("2d");
            ctx.drawImage(img, 0, 0, c.width, c.height);
            const px = ctx.getImageData(0, 0, c.width, c.height).data;
            const out = [];
            for (let i = 0; i < px.length; i += 4 * 97) out.push(px[i]);
            return out;
        }""",
        side,
    )


def position(daemon: Daemon, device: str) -> dict[str, Any]:
    pos: dict[str, Any] = daemon.get("state")["devices"][device]["position"]
    return pos


# -- the tests -------------------------------------------------------------------------------


def test_the_page_loads_clean_and_both_cameras_stream(browser: Browser, daemon: Daemon) -> None:
    page = browser.page
    for side in ("left", "right"):
        until(
            lambda s=side: page.evaluate(f"document.querySelector('#cam-{s}').naturalWidth") > 0,
            10,
            f"the {side} camera's first frame",
        )
        assert page.evaluate(f"document.querySelector('#cam-{side}').naturalWidth") == 768
    before = {side: frame_digest(page, side) for side in ("left", "right")}
    counters = {side: page.text_content(f"#cam-{side}-info") for side in ("left", "right")}
    for side in ("left", "right"):
        until(
            lambda s=side: frame_digest(page, s) != before[s],
            5,
            f"a new {side} frame shown",
        )
        until(
            lambda s=side: page.text_content(f"#cam-{s}-info") != counters[s],
            5,
            f"the {side} frame counter moving",
        )
    assert page.text_content("#readiness") == "READY"
    assert page.is_visible("#mode")  # the simulated rig's badge
    # The overlay switch restarts both streams on fresh tickets.
    page.click(".switch")
    until(lambda: "overlay" not in page.get_attribute("#cam-left", "src"), 5, "plain stream")
    page.click(".switch")
    until(lambda: "overlay=1" in page.get_attribute("#cam-left", "src"), 5, "overlay stream")
    page.wait_for_timeout(500)
    assert browser.errors == []


def test_a_jog_from_the_page_moves_a_pan_tilt_unit(browser: Browser, daemon: Daemon) -> None:
    page = browser.page
    # Vergence off first, or it would turn the head back to the object.
    page.click("#vergence")
    until(lambda: daemon.get("state")["control"]["vergence"] is False, 5, "vergence off")
    until(lambda: page.text_content("#vergence b") == "off", 5, "the switch showing off")
    until(lambda: daemon.get("state")["devices"]["ptu_left"]["state"] == "ready", 5, "ptu idle")

    page.click('#device-tabs [data-tab="ptu_left"]')
    page.click('[data-panel="ptu_left"] .seg.step button[data-step="5"]')
    pan0 = position(daemon, "ptu_left")["pan_deg"]
    page.click('[data-panel="ptu_left"] .jog.right')  # one step: pan + 5°
    until(
        lambda: abs(position(daemon, "ptu_left")["pan_deg"] - (pan0 + 5)) < 0.2,
        5,
        "the left unit panned by one step",
    )
    pan1 = position(daemon, "ptu_left")["pan_deg"]
    # The page shows it too.
    until(
        lambda: abs(float(page.text_content('[data-panel="ptu_left"] [data-pos="pan_deg"]'))
                    - pan1) < 0.1,
        5, "the panel's pan readout",
    )  # fmt: skip

    # Held down, the button keeps stepping until it is let go.
    tilt0 = position(daemon, "ptu_left")["tilt_deg"]
    page.click('[data-panel="ptu_left"] .seg.step button[data-step="1"]')
    box = page.locator('[data-panel="ptu_left"] .jog.down').bounding_box()
    page.mouse.move(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    page.mouse.down()
    page.wait_for_timeout(1200)
    page.mouse.up()
    page.wait_for_timeout(400)
    tilt1 = position(daemon, "ptu_left")["tilt_deg"]
    assert tilt1 < tilt0 - 2.5, (tilt0, tilt1)  # several 1° steps, downwards
    page.wait_for_timeout(300)
    assert abs(position(daemon, "ptu_left")["tilt_deg"] - tilt1) < 0.1  # stopped on release

    # Back where it was, so that vergence finds the object again.
    daemon.post("ptu/left/move_to", {"pan_deg": pan0, "tilt_deg": tilt0})
    page.click("#vergence")
    until(lambda: daemon.get("state")["control"]["vergence"] is True, 5, "vergence on")
    assert browser.errors == []


def test_a_grasp_from_the_page_completes_and_is_plotted(browser: Browser, daemon: Daemon) -> None:
    page = browser.page
    until(lambda: ready(daemon), 20, "the rig ready")
    page.wait_for_timeout(1500)  # vergence fixates the object again after the jogs
    page.select_option("#method", "paper")
    page.click("#grasp-start")
    until(lambda: daemon.get("state")["control"]["grasp"] is not None or
          page.text_content("#grasp-id") != "—", 5, "the grasp started")  # fmt: skip
    page.wait_for_selector("#grasp-outcome:not(.running):not(.idle)", timeout=40000)
    gid = page.text_content("#grasp-id")
    record = daemon.get(f"grasp/{gid}")
    assert record["state"] == "done"
    reps = len(record["repetitions"])
    assert reps >= 1
    shown = page.text_content("#grasp-outcome").replace(" ", "_").lower()
    assert shown == record["outcome"], (shown, record["outcome"], record["reason"])
    assert page.text_content("#grasp-reason") == record["reason"]
    assert page.text_content("#grasp-reps") == str(reps)
    assert page.text_content("#grasp-method") == "· paper"
    # Both plots hold one point per repetition, the approach plot the record's errors.
    lengths = page.evaluate(
        "[window.graspd.plots.approach.data[0].length, window.graspd.plots.timing.data[0].length]"
    )
    assert lengths == [reps, reps]
    plotted = page.evaluate("window.graspd.plots.approach.data.slice(1)")
    for k in range(3):
        want = [r["error_mm"][k] for r in record["repetitions"]]
        assert all(math.isclose(a, b, abs_tol=1e-9) for a, b in zip(plotted[k], want, strict=True))
    print(f"grasp {gid}: {record['outcome']} after {reps} repetitions ({record['reason']})")
    assert browser.errors == []


def test_a_login_after_a_grasp_shows_no_error(browser: Browser, daemon: Daemon) -> None:
    """Login, grasp, logout, login: no console error and no error toast (the config used to
    be written into a reason line that the grasp's outcome had replaced)."""
    page = browser.page
    until(lambda: ready(daemon), 20, "the rig ready")
    release(daemon)  # the grasp before may hold the object: a grasp now would get 409
    started = daemon.post("grasp", {"method": "lsq"})
    until(lambda: daemon.get(f"grasp/{started['id']}")["state"] == "done", 40, "the grasp done")
    page.wait_for_selector("#grasp-outcome:not(.running):not(.idle)", timeout=10000)
    page.click("#logout")
    page.wait_for_selector("#login-open:not(.hidden)")
    page.click("#login-open")
    page.fill("#login-token", TOKEN)
    page.click("#login-submit")
    page.wait_for_selector("#who.authed")
    page.wait_for_selector("#link.ok")
    page.wait_for_timeout(1000)  # the config is read again after the login
    assert page.query_selector_all("#toasts .toast.error") == []
    assert browser.errors == []


def test_place_and_release_from_the_page(browser: Browser, daemon: Daemon) -> None:
    """Place with the fields empty (a free spot), then Release: the held line follows."""
    page = browser.page
    until(lambda: ready(daemon), 20, "the rig ready")
    if daemon.get("held")["held"] is None:
        started = daemon.post("grasp", {"method": "lsq"})
        until(lambda: daemon.get(f"grasp/{started['id']}")["state"] == "done", 40, "grasped")
    if daemon.get("held")["held"] is None:
        pytest.skip("the grasp did not take the object: nothing to put down")
    page.wait_for_selector("#held.held")
    for k in "xyz":
        page.fill(f"#place-{k}", "")
    page.click("#place-start")
    until(lambda: daemon.get("held")["held"] is None and
          daemon.get("state")["control"]["place"] is None, 40, "put down")  # fmt: skip
    until(lambda: page.text_content("#held") == "Nothing held", 10, "the page says so")
    assert not page.query_selector("#held.held")
    truth = daemon.get("sim/truth")["objects"][0]
    assert truth["state"] == "resting", truth
    page.wait_for_selector("#release:not([disabled])")
    page.click("#release")  # nothing held: the jaws open where they are, no error
    until(lambda: daemon.get("state")["control"]["place"] is None, 20, "released")
    assert page.query_selector_all("#toasts .toast.error") == []
    assert browser.errors == []


def release(daemon: Daemon) -> None:
    """Open the jaws if the controller holds something (and wait for the release)."""
    if daemon.get("held")["held"] is not None:
        daemon.post("release")
        until(lambda: daemon.get("state")["control"]["place"] is None, 20, "released")


def test_the_device_panels_are_built_from_the_state(browser: Browser, daemon: Daemon) -> None:
    page = browser.page
    movers = [n for n, d in daemon.get("state")["devices"].items() if d["kind"] != "camera"]
    page.wait_for_selector(f'#device-tabs [data-tab="{movers[-1]}"]')
    tabs = page.eval_on_selector_all(
        "#device-tabs [data-tab]:not(#sim-tab)", "els => els.map(e => e.dataset.tab)"
    )
    assert tabs == movers
    panels = page.eval_on_selector_all(
        ".devices > .tab-panel.device", "els => els.map(e => e.dataset.device)"
    )
    assert panels == movers
    # Each panel's jogs address its own device: the PTUs' by their side.
    sides = page.eval_on_selector_all(
        '[data-panel="ptu_right"] [data-ptu]', "els => [...new Set(els.map(e => e.dataset.ptu))]"
    )
    assert sides == ["right"]
    assert browser.errors == []


def test_the_dashboard_screenshot(browser: Browser, daemon: Daemon, tmp_path: Path) -> None:
    shot = Path(os.environ.get(SCREENSHOT_ENV) or tmp_path / "dashboard.png")
    page = browser.page
    page.set_viewport_size({"width": 1280, "height": 800})
    page.click('[data-tab="plots"]')
    page.click('#device-tabs [data-tab="arm"]')
    page.mouse.move(1, 790)  # no hover highlight
    page.wait_for_timeout(600)
    shot.parent.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(shot))
    assert shot.stat().st_size > 50_000
    page.click('#device-tabs [data-tab="ptu_left"]')


class Poller(threading.Thread):
    """GET one route over and over on a connection of its own, keeping (sent, received,
    what) for each answer: a thread per route, so that neither waits for the other."""

    def __init__(
        self, daemon: Daemon, path: str, pick: Callable[[Any], Any], pause_s: float
    ) -> None:
        super().__init__(daemon=True)
        self.port, self.path, self.pick = daemon.port, f"/api/v1/{path}", pick
        self.pause_s = pause_s
        self.samples: list[tuple[float, float, Any]] = []
        self.done = threading.Event()

    def run(self) -> None:
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=10)
        try:
            while not self.done.is_set():
                sent = time.monotonic()
                conn.request("GET", self.path)
                body = json.loads(conn.getresponse().read())
                self.samples.append((sent, time.monotonic(), self.pick(body)))
                time.sleep(self.pause_s)
        finally:
            conn.close()

    def latest(self) -> Any:
        return self.samples[-1][2] if self.samples else None


def test_the_estop_halts_a_moving_arm_within_200_ms(browser: Browser, daemon: Daemon) -> None:
    """Click to halt, measured through the API: the arm's state no longer "moving"
    (GET state) and the gripper at rest (GET sim/truth: the arm's own position is its
    last WH reply, which comes only once a move has ended). A poll's answer counts from
    when it arrived, so the figure is an upper bound."""
    page = browser.page
    until(lambda: ready(daemon), 20, "the rig ready")
    start = daemon.get("sim/truth")["gripper"]["position_mm"]
    # A long move: the base turns by more than 100° at the slowest speed (about a second).
    x, y = (-150.0, 150.0) if start[1] <= 0 else (-150.0, -150.0)
    box = page.locator("#estop").bounding_box()
    assert box is not None
    cx, cy = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    assert page.evaluate(f"!!document.elementFromPoint({cx}, {cy}).closest('#estop')")

    states = Poller(daemon, "state", lambda b: (b["devices"]["arm"]["state"],
                                                b["devices"]["arm"]["position"]),
                    POLL_PAUSE_S[0])  # fmt: skip
    truth = Poller(daemon, "sim/truth", lambda b: b["gripper"]["position_mm"], POLL_PAUSE_S[1])
    outcome: list[tuple[int, Any]] = []
    mover = threading.Thread(
        target=lambda: outcome.append(
            daemon.call("POST", "arm/move_to", {"x_mm": x, "y_mm": y, "z_mm": 200.0})
        )
    )
    states.start()
    truth.start()
    try:
        until(lambda: states.latest() and truth.latest(), 5, "the first polls")
        mover.start()
        until(
            lambda: states.latest() is not None and states.latest()[0] == "moving"
            and truth.latest() is not None and math.dist(truth.latest(), start) > 5.0,
            5, "the arm moving",
        )  # fmt: skip
        # A real click on the button: the mouse goes down and up where it is on screen.
        clicked, clicked_wall = time.monotonic(), time.time()
        page.mouse.click(cx, cy)
        time.sleep(1.2)
    finally:
        states.done.set()
        truth.done.set()
        states.join(10)
        truth.join(10)
        mover.join(10)

    before = [s for s in truth.samples if s[1] < clicked]
    after = [s for s in truth.samples if s[1] >= clicked]
    final = after[-1][2]
    # Still under way at the click: it went on from where the last poll before it saw it.
    assert math.dist(before[-1][2], final) > 1.0, "the arm was not moving at the click"
    assert states.samples[-1][2][0] == "faulted"  # latched until reset
    not_moving = next(s for s in states.samples if s[1] >= clicked and s[2][0] != "moving")
    rest = len(after) - 1
    while rest > 0 and math.dist(after[rest - 1][2], final) <= 0.05:
        rest -= 1
    assert rest < len(after) - 1, "the gripper never came to rest"
    halted = max(not_moving[1], after[rest][1]) - clicked
    events = daemon.get(f"events?since={clicked_wall - 1}")["events"]
    latched = next(e["time"] for e in events if e["device"] == "arm" and e["state"] == "faulted")
    reported = next((s for s in states.samples if s[1] >= clicked
                     and s[2][1] != states.samples[0][2][1]), None)  # fmt: skip
    sent = page.evaluate("(performance.timeOrigin + window.graspd.estopSentAt) / 1000")
    print(
        f"E-stop: halted {1000 * halted:.0f} ms after the click (arm not moving by "
        f"{1000 * (not_moving[1] - clicked):.0f} ms, gripper at rest by "
        f"{1000 * (after[rest][1] - clicked):.0f} ms, upper bounds from "
        f"{len(states.samples)} + {len(truth.samples)} polls); the page sent the stop after "
        f"{1000 * (sent - clicked_wall):.0f} ms, the daemon logged the arm faulted after "
        f"{1000 * (latched - clicked_wall):.0f} ms; the arm's reported "
        "position caught up after "
        + (f"{1000 * (reported[1] - clicked):.0f} ms" if reported else "more than 1.2 s")
    )
    assert halted < ESTOP_BUDGET_S, f"halted {1000 * halted:.0f} ms after the click"
    assert "button" in daemon.get("state")["estop"]["reason"]
    # Cut short, not finished: far from its target, and the move says why.
    assert math.dist(final[:2], (x, y)) > 50.0
    status, body = outcome[0]
    assert status == 200 and body["interrupted"] is True, outcome
    assert math.dist(final[:2], (body["reached"]["x_mm"], body["reached"]["y_mm"])) < 5.0

    # The page shows the latch, and its Reset clears it.
    page.wait_for_selector("#banner:not(.hidden)")
    assert "EMERGENCY STOP LATCHED" in page.text_content("#banner-text")
    assert page.text_content("#readiness") == "E-STOP LATCHED"
    page.click("#reset")
    until(lambda: not daemon.get("state")["estop"]["latched"], 5, "the latch cleared")
    until(lambda: ready(daemon), 20, "the rig ready again")
    page.wait_for_selector("#banner", state="hidden")
    assert browser.errors == []


def test_the_escape_key_is_an_estop(browser: Browser, daemon: Daemon) -> None:
    page = browser.page
    assert "Esc" in page.text_content("#estop")
    page.keyboard.press("Escape")
    until(lambda: daemon.get("state")["estop"]["latched"], 2, "the e-stop latched")
    assert "Esc key" in daemon.get("state")["estop"]["reason"]
    daemon.post("reset")
    until(lambda: ready(daemon), 20, "the rig ready again")
    assert browser.errors == []


def test_the_token_survives_a_reload_and_a_wrong_one_gets_a_clear_401(
    browser: Browser, daemon: Daemon
) -> None:
    page = browser.page
    page.reload()
    page.wait_for_selector("#who.authed")
    assert not page.is_visible("#login")  # no dialog: the saved token still works
    assert page.evaluate("localStorage.getItem('graspd.token')") == TOKEN
    page.wait_for_selector("#link.ok")
    assert browser.errors == []

    page.click("#logout")
    page.wait_for_selector("#login-open:not(.hidden)")
    page.click("#login-open")
    page.fill("#login-token", "not-the-token")
    page.click("#login-submit")
    page.wait_for_selector("#login-error:not(.hidden)")
    message = page.text_content("#login-error")
    assert "401 Unauthorized" in message and "refused" in message, message
    assert page.evaluate("localStorage.getItem('graspd.token')") is None
    # Chromium reports the refused request itself; nothing else may go wrong.
    assert all("401" in e for e in browser.errors), browser.errors
    browser.errors.clear()

    page.fill("#login-token", TOKEN)
    page.click("#login-submit")
    page.wait_for_selector("#who.authed")
    page.wait_for_selector("#link.ok")
    assert browser.errors == []


def test_the_simulator_panel_places_disturbs_and_switches_faults(
    browser: Browser, daemon: Daemon
) -> None:
    page = browser.page
    page.click('#device-tabs [data-tab="sim"]')
    until(lambda: page.input_value("#sim-object input[name=x]") != "", 5, "the form filled in")

    truth = daemon.get("sim/truth")
    page.select_option("#sim-bump select[name=side]", "left")
    page.fill("#sim-bump input[name=pan_deg]", "2")
    page.fill("#sim-bump input[name=tilt_deg]", "0")
    page.click("#sim-bump button[type=submit]")
    until(
        lambda: abs(math.degrees(daemon.get("sim/truth")["ptu"]["left"][0]
                                 - truth["ptu"]["left"][0]) - 2.0) < 0.5,
        5, "the left head knocked by 2° of pan",
    )  # fmt: skip

    page.fill("#sim-stand input[name=x_mm]", str(round(truth["stand"]["x_mm"] + 10)))
    page.click("#sim-stand button[type=submit]")
    until(
        lambda: abs(daemon.get("sim/truth")["stand"]["x_mm"] - round(truth["stand"]["x_mm"] + 10))
        < 0.01,
        5, "the stand moved on the table",
    )  # fmt: skip

    for name, value in (("x", "290"), ("y", "20"), ("z", "0")):
        page.fill(f"#sim-object input[name={name}]", value)
    page.click("#sim-object button[type=submit]")
    until(
        # Where MuJoCo has it: resting on the table, a contact's depth (microns) into it.
        lambda: math.dist(daemon.get("sim/truth")["object"]["base_mm"], (290.0, 20.0, 0.0)) < 0.1,
        5, "the object placed",
    )  # fmt: skip

    page.select_option("#sim-fault select[name=device]", "stand")
    page.select_option("#sim-fault select[name=mode]", "delay")
    page.fill("#sim-fault input[name=count]", "1")
    page.click("#sim-fault button[type=submit]")
    page.wait_for_selector("#sim-faults span.on")
    assert "stand: delay" in page.text_content("#sim-faults")
    page.click("#sim-clear")
    page.wait_for_selector("#sim-faults span.on", state="detached")
    assert all(f is None for f in daemon.get("sim/faults")["faults"].values())
    page.click('#device-tabs [data-tab="ptu_left"]')
    assert browser.errors == []


def test_usable_at_tablet_width(browser: Browser, daemon: Daemon) -> None:
    page = browser.page
    page.set_viewport_size({"width": 800, "height": 1100})
    try:
        page.wait_for_timeout(300)
        assert page.evaluate("document.documentElement.scrollWidth") <= 800
        # Everything is reachable by scrolling, and the E-stop stays on screen.
        page.evaluate("window.scrollTo(0, document.body.scrollHeight)")
        page.wait_for_timeout(200)
        box = page.locator("#estop").bounding_box()
        assert box is not None and box["y"] >= 0 and box["y"] + box["height"] <= 1100
        assert box["x"] + box["width"] <= 800
        for sel in ("#cam-left", "#cam-right", "#grasp-start", "#plot-approach", "#home"):
            b = page.locator(sel).bounding_box()
            assert b is not None and b["width"] > 0 and b["x"] + b["width"] <= 800, sel
        cam = page.locator("#cam-left").bounding_box()
        assert cam is not None and cam["width"] > 300  # both views still side by side
    finally:
        page.evaluate("window.scrollTo(0, 0)")
        page.set_viewport_size({"width": 1280, "height": 800})
    assert browser.errors == []
