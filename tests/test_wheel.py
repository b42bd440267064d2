"""The wheel: built from the sources alone, installed (not editable) into a fresh virtual
environment, ``graspd serve`` run from an empty folder serves the dashboard and starts its
render worker. Slow (an install of every dependency): ``make test-slow``, which CI runs."""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("server", "web", "pyproject.toml", "setup.py", "MANIFEST.in", "README.md")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _get(url: str) -> tuple[int, bytes]:
    try:
        with urllib.request.urlopen(url, timeout=5) as r:
            return r.status, r.read()
    except OSError:
        return 0, b""


def _children(pid: int) -> list[str]:
    """The command lines of ``pid``'s child processes."""
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        for child in (task / "children").read_text().split():
            with contextlib.suppress(OSError):
                out.append(
                    Path(f"/proc/{child}/cmdline").read_bytes().replace(b"\0", b" ").decode()
                )
    return out


@pytest.mark.slow
@pytest.mark.timeout(1200)
def test_the_installed_wheel_serves_the_dashboard_and_renders_in_a_worker(tmp_path: Path) -> None:
    src = tmp_path / "src"
    src.mkdir()
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(ROOT / name, src / name)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    run = {"check": True, "env": env, "capture_output": True}
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                    str(tmp_path / "dist"), str(src)], **run)  # fmt: skip
    (wheel,) = (tmp_path / "dist").glob("graspd-*.whl")
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], **run)
    subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", str(wheel)], **run)

    elsewhere = tmp_path / "elsewhere"  # no repository, no web/ here
    elsewhere.mkdir()
    port = _free_port()
    log = tmp_path / "serve.log"
    with log.open("wb") as out:
        proc = subprocess.Popen(
            [str(venv / "bin" / "graspd"), "serve", "--port", str(port), "--viz-port", "0"],
            cwd=elsewhere, env=env, stdout=out, stderr=subprocess.STDOUT,
        )  # fmt: skip
    try:
        base = f"http://127.0.0.1:{port}"
        deadline = time.monotonic() + 120
        state: dict = {}
        while not state.get("ready"):
            assert proc.poll() is None, log.read_text()
            assert time.monotonic() < deadline, (state, log.read_text())
            time.sleep(0.5)
            status, body = _get(f"{base}/api/v1/state")
            state = json.loads(body) if status == 200 else {}
        status, page = _get(f"{base}/")
        assert status == 200 and page == (ROOT / "web" / "index.html").read_bytes()
        status, js = _get(f"{base}/static/js/app.js")
        assert status == 200 and js == (ROOT / "web" / "js" / "app.js").read_bytes()
        # The frames come from the render worker, which runs the installed package.
        workers = [c for c in _children(proc.pid) if "server.sim.render_worker" in c]
        assert workers and workers[0].startswith(str(venv / "bin" / "python")), workers
        assert "render_worker_lost" not in log.read_text()
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    assert proc.returncode == 0, log.read_text()
