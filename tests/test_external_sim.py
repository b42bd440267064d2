"""graspd serve with the external-sim config against a separately started graspd sim."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_daemon import ROOT, all_up, poll_until, serve, stop

pytestmark = pytest.mark.slow  # `make test-fast` leaves this file out


def test_serve_drives_a_separate_graspd_sim(tmp_path: Path) -> None:
    ports_file = tmp_path / "ports.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    sim = subprocess.Popen(
        [sys.executable, "-m", "server", "sim", "--ports-json", str(ports_file),
         "--time-scale", "0.05", "--workdir", str(tmp_path / "ptys")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    try:
        deadline = time.monotonic() + 30
        while not ports_file.exists():
            assert sim.poll() is None, sim.communicate()[1]
            assert time.monotonic() < deadline, "graspd sim wrote no ports file"
            time.sleep(0.1)
        ports = json.loads(ports_file.read_text())
        assert set(ports) >= {"ptu_left", "ptu_right", "stand", "arm", "camera_left"}
        # The shipped example, pointed at this run's ports file and nothing else changed.
        example = (ROOT / "config" / "external-sim.toml").read_text()
        config = tmp_path / "external-sim.toml"
        config.write_text(example.replace("/tmp/graspd-sim/ports.json", str(ports_file)))
        proc, port = serve(tmp_path, "--config", str(config))
        state = poll_until(proc, port, all_up)
        assert not state["simulated"]  # the daemon drives it as hardware
        for name in ("camera_left", "camera_right"):
            assert state["devices"][name]["frames"]["height"] == 576
        stderr = stop(proc, signal.SIGTERM)
        assert "device=arm state=ready" in stderr
    finally:
        sim.send_signal(signal.SIGTERM)
        try:
            sim.communicate(timeout=15)
        finally:
            if sim.poll() is None:
                sim.kill()
    assert sim.returncode == 0
