"""The dashboard's 3-D tab in Chromium when viser's port is taken: viser binds the next free
one, GET config names it, and the tab shows the viser scene from there (not a dead frame).

A daemon of its own (``--viz-port`` on a port this test holds), a browser of its own.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest
from web_support import CHROMIUM, CHROMIUM_ARGS, CONFIG, ROOT, TOKEN, free_port, stop

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not CHROMIUM.exists(), reason="Debian's Chromium is not installed"),
]


def _up(port: int, proc: subprocess.Popen[bytes], log: Path) -> None:
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        assert proc.poll() is None, log.read_text(errors="replace")[-3000:]
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/v1/config", timeout=2):
                return
        except OSError:
            time.sleep(0.2)
    raise AssertionError("graspd serve did not come up")


def test_the_3d_tab_shows_viser_when_its_port_is_taken(tmp_path: Path) -> None:
    sync_api = pytest.importorskip("playwright.sync_api")
    config = tmp_path / "sim.toml"
    config.write_text(CONFIG)
    port = free_port()
    log = tmp_path / "graspd.log"
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        asked = taken.getsockname()[1]
        cmd = [sys.executable, "-m", "server", "serve", "--log-level", "warning",
               "--config", str(config), "--port", str(port), "--token", TOKEN,
               "--viz-port", str(asked)]  # fmt: skip
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        with log.open("wb") as out:
            proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, cwd=tmp_path,
                                    env=env)  # fmt: skip
        try:
            _up(port, proc, log)
            with sync_api.sync_playwright() as p:
                browser = p.chromium.launch(
                    executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True
                )
                try:
                    page = browser.new_page(viewport={"width": 1280, "height": 800})
                    errors: list[str] = []
                    page.on("pageerror", lambda e: errors.append(str(e)))
                    page.set_default_timeout(30000)
                    page.goto(f"http://127.0.0.1:{port}/")
                    page.wait_for_selector("#login[open]")
                    page.fill("#login-token", TOKEN)
                    page.click("#login-submit")
                    page.wait_for_selector("#who.authed")
                    page.click('[data-tab="view3d"]')
                    frame_el = page.wait_for_selector("#view3d iframe")
                    src = frame_el.get_attribute("src") or ""
                    bound = int(src.rstrip("/").rsplit(":", 1)[1])
                    assert bound != asked, src
                    frame = frame_el.content_frame()
                    assert frame is not None
                    # viser's client: its page loads and draws into a canvas (WebGL).
                    frame.wait_for_selector("canvas", timeout=60000)
                    assert errors == []
                finally:
                    browser.close()
        finally:
            stop(proc)
