"""What the browser tests share: Debian's Chromium and its flags, the daemon's config and
token, a free port."""

from __future__ import annotations

import socket
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
TOKEN = "web-test-token"

# Ten times faster than real time, so homing and a grasp take seconds; the arm at its
# slowest speed level (SP 0: every joint at a tenth of its top speed), so that a long move
# still lasts about a second of wall time and the E-stop has something to stop.
CONFIG = """\
[rig]
simulated = true
time_scale = 0.1

[devices.arm]
speed = 0
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def stop(proc: subprocess.Popen[bytes]) -> None:
    """End a daemon started by a test: terminate, and kill it if it will not go."""
    proc.terminate()
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
