"""The TOML config: the examples load, and mistakes are refused with the key and the file."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import pytest

from server.daemon.config import ConfigError, DaemonConfig, load_config, parse_config
from server.devices.arm.movemaster.config import ArmConfig
from server.tables import Invalid, convert

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "config"


def write(tmp_path: Path, text: str, name: str = "rig.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def ports_file(tmp_path: Path) -> Path:
    ports = {
        "ptu_left": "/tmp/sim/ptu_left",
        "ptu_right": "/tmp/sim/ptu_right",
        "stand": "/tmp/sim/stand",
        "arm": "/tmp/sim/arm",
        "camera_left": "http://127.0.0.1:8081/left.mjpg",
        "camera_right": "http://127.0.0.1:8081/right.mjpg",
        "control": "http://127.0.0.1:8081",
    }
    path = tmp_path / "ports.json"
    path.write_text(json.dumps(ports))
    return path


def test_defaults_are_the_embedded_simulated_rig():
    config = DaemonConfig()
    assert config.rig.simulated
    assert config.server.host == "127.0.0.1" and config.server.port == 8080
    assert config.server.token is None
    assert list(config.devices) == ["ptu_left", "ptu_right", "stand", "arm"]
    types = [d.type for d in config.devices.values()]
    assert types == ["dperception", "dperception", "isel", "movemaster"]
    c = config.control
    assert (c.k_x, c.k_y, c.k_z, c.d_x_mm, c.tolerance_mm, c.max_repetitions) == (
        0.6,
        0.6,
        0.6,
        40.0,
        1.0,
        30,
    )
    assert c.grasp_method == "lsq" and c.vergence_at_start


def test_the_real_hardware_example_loads():
    config = load_config(EXAMPLES / "real-hardware.toml")
    assert not config.rig.simulated
    d = config.devices
    assert d["ptu_left"].serial.port == "/dev/ttyUSB0"
    arm = d["arm"].serial
    assert (arm.bytesize, arm.parity, arm.stopbits) == (7, "E", 2)
    assert d["stand"].travel_mm == (315.0, 315.0, 800.0)
    assert config.cameras.left.source == "0"
    assert config.path == str(EXAMPLES / "real-hardware.toml")


def test_the_external_sim_example_loads_with_the_simulators_ports_file(tmp_path):
    path = EXAMPLES / "external-sim.toml"
    data = tomllib.loads(path.read_text())
    assert data["rig"]["ports_file"]  # the example names the file; point it at ours
    data["rig"]["ports_file"] = str(ports_file(tmp_path))
    config = parse_config(data, path)
    d = config.devices
    arm = d["arm"].serial
    assert arm.port == "/tmp/sim/arm"
    # The simulator's ptys cannot hold parity: 8N1 whatever the arm's defaults say.
    assert (arm.bytesize, arm.parity, arm.stopbits) == (8, "N", 1)
    assert d["ptu_right"].serial.port == "/tmp/sim/ptu_right"
    assert config.cameras.left.source == "http://127.0.0.1:8081/left.mjpg"
    assert config.cameras.left.frame_timeout_s == 3.0
    assert config.rig.sim_control == "http://127.0.0.1:8081"


def test_a_relative_ports_file_is_found_beside_the_config(tmp_path):
    ports_file(tmp_path)
    path = write(tmp_path, '[rig]\nsimulated = false\nports_file = "ports.json"\n')
    assert load_config(path).devices["stand"].serial.port == "/tmp/sim/stand"


def test_a_missing_ports_file_says_to_start_the_simulator(tmp_path):
    path = write(tmp_path, '[rig]\nsimulated = false\nports_file = "nope.json"\n')
    with pytest.raises(ConfigError, match=r"nope\.json not found \(is `graspd sim` running"):
        load_config(path)


def test_a_misspelt_key_is_refused_naming_the_key_the_table_and_the_file(tmp_path):
    path = write(tmp_path, '[devices.ptu_left.serial]\nport = "/dev/ttyUSB0"\nbaudrat = 9600\n')
    with pytest.raises(ConfigError) as e:
        load_config(path)
    message = str(e.value)
    assert message.startswith(
        f"config error in {path}: unknown key 'baudrat' in [devices.ptu_left.serial]"
    )
    assert "did you mean 'baudrate'" in message


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("[server]\nport = '8080'\n", "key 'port' in [server] must be an integer, not a string"),
        ("[server]\nport = 80.5\n", "key 'port' in [server] must be an integer, not a float"),
        ("[rig]\nsimulated = 1\n", "key 'simulated' in [rig] must be true or false"),
        ("[control]\nk_x = true\n", "key 'k_x' in [control] must be a number, not a boolean"),
        ("[rig]\nsim_control = 'http://x'\n", "unknown key 'sim_control' in [rig]"),
        ("path = 'x'\n", "unknown key 'path' at the top level"),
        (
            "[devices.stand]\ntravel_mm = [1.0, 2.0, 'x']\n",
            "key 'travel_mm[2]' in [devices.stand] must be a number, not a string",
        ),
        ("[devices.gripper]\nspeed = 3\n", "[devices.gripper] needs a 'type' (one of"),
        (
            "[devices.arm]\ntype = 'movemastr'\n",
            "key 'type' in [devices.arm]: no device type 'movemastr' (did you mean 'movemaster'?",
        ),
        (
            "[devices.arm.workspace]\nz_minmm = 3.0\n",
            "unknown key 'z_minmm' in [devices.arm.workspace] (did you mean 'z_min_mm'?)",
        ),
        (
            "[control]\ngrasp_method = 'magic'\n",
            "key 'grasp_method' in [control] must be one of 'paper', 'lsq', 'adaptive'",
        ),
        ("[server]\ntoken = 5\n", "key 'token' in [server] must be a string, not an integer"),
        ("[devices.stand]\ntravel_mm = [1.0, 2.0]\n", "must hold 3 items, not 2"),
        ("[devices]\narm = 3\n", "key 'arm' in [devices] must be a table"),
        ("[cameras]\nleft = 3\n", "key 'left' in [cameras] must be a table, not an integer"),
        ("[cameras.left]\nfps = -1\n", "[cameras.left]: fps, frame_timeout_s"),
        ("[control]\nwatchdog_stall_s = 0\n", "key 'watchdog_stall_s' in [control] must be > 0"),
        ("[frobnicate]\nx = 1\n", "unknown key 'frobnicate' at the top level"),
        # The name is the table's key: there is no name key to contradict it.
        ("[devices.arm]\nname = 'robot'\n", "unknown key 'name' in [devices.arm]"),
        ("[server\n", "not valid TOML"),
    ],
)
def test_wrong_values_are_refused(tmp_path, text, expected):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as e:
        load_config(path)
    assert str(e.value).startswith(f"config error in {path}: ")
    assert expected in str(e.value)


def test_an_int_is_accepted_for_a_float(tmp_path):
    config = load_config(write(tmp_path, "[control]\nk_x = 1\n"))
    assert config.control.k_x == 1.0 and isinstance(config.control.k_x, float)


def test_real_ports_require_simulated_false(tmp_path):
    path = write(tmp_path, '[devices.arm.serial]\nport = "/dev/ttyUSB3"\n')
    with pytest.raises(ConfigError, match=r"set simulated = false"):
        load_config(path)


def test_real_hardware_needs_every_port(tmp_path):
    path = write(tmp_path, '[rig]\nsimulated = false\n[devices.ptu_left.serial]\nport = "/x"\n')
    with pytest.raises(ConfigError, match=r"missing key 'port' in \[devices.ptu_right.serial\]"):
        load_config(path)


def test_a_port_and_a_ports_file_at_once_are_refused(tmp_path):
    ports_file(tmp_path)
    text = '[rig]\nsimulated = false\nports_file = "ports.json"\n[cameras.left]\nsource = "0"\n'
    with pytest.raises(ConfigError, match=r"key 'source' in \[cameras.left\] is also given"):
        load_config(write(tmp_path, text))


def test_a_partial_table_keeps_the_other_defaults(tmp_path):
    config = load_config(write(tmp_path, "[devices.arm.workspace]\nz_min_mm = 30.0\n"))
    workspace = config.devices["arm"].workspace
    assert workspace.z_min_mm == 30.0
    assert workspace.z_max_mm == DaemonConfig().devices["arm"].workspace.z_max_mm
    # A sub-table given in part keeps the device's own defaults (7E2), not its class's.
    serial = load_config(write(tmp_path, "[devices.arm.serial]\nbaudrate = 4800\n"))
    assert (serial.devices["arm"].serial.baudrate, serial.devices["arm"].serial.bytesize) == (
        4800,
        7,
    )


def test_a_second_device_of_a_type_is_a_table_with_its_type(tmp_path):
    text = "[devices.arm_b]\ntype = 'movemaster'\nspeed = 3\n"
    config = load_config(write(tmp_path, text))
    assert list(config.devices)[-1] == "arm_b"
    assert config.devices["arm_b"] == ArmConfig(speed=3)


def test_a_device_table_of_another_type_starts_from_that_types_defaults(tmp_path):
    config = load_config(write(tmp_path, "[devices.arm]\ntype = 'isel'\nspeed_mm_s = 10.0\n"))
    assert config.devices["arm"].type == "isel" and config.devices["arm"].speed_mm_s == 10.0


# -- the generic loader on its own -------------------------------------------------------------


@dataclass
class Inner:
    a: int
    b: tuple[float, ...] = ()


@dataclass
class Outer:
    inner: Inner
    mode: Literal["x", "y"] = "x"
    names: list[str] = field(default_factory=list)
    limits: dict[str, float] = field(default_factory=dict)
    note: str | None = None


def test_the_generic_loader_builds_nested_typed_dataclasses():
    data = {"inner": {"a": 1, "b": [1, 2.5]}, "names": ["p"], "limits": {"z": 3}, "note": "n"}
    out = convert(Outer, data)
    assert out == Outer(Inner(1, (1.0, 2.5)), "x", ["p"], {"z": 3.0}, "n")
    with pytest.raises(Invalid, match=r"missing key 'a' in \[inner\]"):
        convert(Outer, {"inner": {}})
    with pytest.raises(Invalid, match=r"key 'names\[0\]' at the top level must be a string"):
        convert(Outer, {"inner": {"a": 1}, "names": [1]})
    with pytest.raises(Invalid, match=r"key 'limits\[...\]' at the top level must be a number"):
        convert(Outer, {"inner": {"a": 1}, "limits": {"z": "high"}})
    with pytest.raises(Invalid, match=r"unknown key 'bb' in \[inner\] \(did you mean 'b'\?\)"):
        convert(Outer, {"inner": {"a": 1, "bb": 2}})


# -- the command line ----------------------------------------------------------------------------


def test_serve_with_a_bad_config_exits_non_zero_naming_the_key(tmp_path):
    bad = write(tmp_path, "[server]\nprot = 8080\n", name="bad.toml")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(
        [sys.executable, "-m", "server", "serve", "--config", str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
        cwd=tmp_path,
    )
    assert proc.returncode != 0
    assert f"config error in {bad}: unknown key 'prot' in [server]" in proc.stderr
