"""Sweeps: on a Dask cluster (a scheduler and a worker started here, on 127.0.0.1), and a
sweep killed half way then resumed from its partial JSON."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from server.cli import main
from server.experiments.scenario import load_scenario
from server.experiments.sweep import scenario_digest

ROOT = Path(__file__).resolve().parents[1]
TABLE1 = ["experiment", "table1", "--method", "lsq,paper", "--seed", "4"]


def _trials(path: Path) -> list[dict[str, Any]]:
    """Per-trial JSON without the one field that is a measurement of the machine."""
    return [
        {k: v for k, v in t.items() if k != "wall_s"}
        for t in json.loads(path.read_text())["trials"]
    ]


def _spawn(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    # The worktree's own code first: the workers unpickle jobs by importing `server`.
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with log.open("wb") as out:
        return subprocess.Popen(
            [sys.executable, "-m", *args],
            cwd=ROOT,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,  # its own group: the nanny's worker process goes with it
        )


def _stop(proc: subprocess.Popen[bytes]) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(10)
    except subprocess.TimeoutExpired:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(5)


@contextlib.contextmanager
def dask_cluster(tmp: Path) -> Iterator[str]:
    """A scheduler and one single-threaded worker, as processes; yields the address."""
    file = tmp / "scheduler.json"
    procs = [
        _spawn(
            ["distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", "0",
             "--no-dashboard", "--scheduler-file", str(file)],
            tmp / "scheduler.log",
        )
    ]  # fmt: skip
    try:
        deadline = time.monotonic() + 60
        while not file.exists() or not file.read_text().strip():
            assert time.monotonic() < deadline, (tmp / "scheduler.log").read_text()
            assert procs[0].poll() is None, (tmp / "scheduler.log").read_text()
            time.sleep(0.1)
        address = json.loads(file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(
            _spawn(
                ["distributed.cli.dask_worker", address, "--host", "127.0.0.1",
                 "--nthreads", "1", "--nworkers", "1", "--no-dashboard"],
                tmp / "worker.log",
            )
        )  # fmt: skip
        yield address
    finally:
        for proc in reversed(procs):
            _stop(proc)


@pytest.mark.timeout(300)
def test_a_sweep_on_a_dask_cluster_gives_the_local_per_trial_json(tmp_path: Path, capsys) -> None:
    local, remote = tmp_path / "local.json", tmp_path / "dask.json"
    assert main([*TABLE1, "--trials-per-range", "1", "--json", str(local)]) == 0
    with dask_cluster(tmp_path) as address:
        assert main([*TABLE1, "--trials-per-range", "1", "--json", str(remote),
                     "--scheduler", address]) == 0  # fmt: skip
    err = capsys.readouterr().err
    assert "6/6 trials" in err  # progress as the results came back
    doc = json.loads(remote.read_text())
    assert doc["meta"]["scheduler"] == address and doc["meta"]["complete"] is True
    trials = _trials(remote)
    assert len(trials) == 6 and {t["method"] for t in trials} == {"lsq", "paper"}
    assert all(t["outcome"] != "error" for t in trials), trials
    assert trials == _trials(local)


def test_a_bad_scheduler_is_a_clear_error(capsys) -> None:
    assert main([*TABLE1, "--scheduler", "127.0.0.1:8786"]) == 2
    assert "tcp://HOST:PORT" in capsys.readouterr().err
    assert main([*TABLE1, "--scheduler", "tcp://127.0.0.1:8786", "--workers", "2"]) == 2
    assert main([*TABLE1, "--resume"]) == 2
    assert "--resume needs --json" in capsys.readouterr().err


@pytest.mark.timeout(300)
def test_a_sweep_killed_half_way_resumes_from_its_partial_json(tmp_path: Path, capsys) -> None:
    out = tmp_path / "sweep.json"
    args = [*TABLE1, "--trials-per-range", "3", "--json", str(out)]  # 18 trials
    proc = _spawn(["server", *args], tmp_path / "run.log")
    try:
        deadline = time.monotonic() + 200
        partial: dict[str, Any] = {}
        while len(partial.get("trials", ())) < 3:
            assert proc.poll() is None, (tmp_path / "run.log").read_text()
            assert time.monotonic() < deadline
            time.sleep(0.05)
            with contextlib.suppress(FileNotFoundError, ValueError):
                partial = json.loads(out.read_text())  # replaced whole, never half written
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        _stop(proc)
    assert partial["meta"]["complete"] is False
    kept = json.loads(out.read_text())["trials"]
    assert 3 <= len(kept) < 18

    capsys.readouterr()
    assert main([*args, "--resume"]) == 0
    assert f"resuming: {len(kept)} of 18 trials" in capsys.readouterr().err
    doc = json.loads(out.read_text())
    assert doc["meta"]["complete"] is True and len(doc["trials"]) == 18
    keys = [(t["seed"], t["method"]) for t in doc["trials"]]
    assert len(set(keys)) == 18
    # The kept trials are taken as they were (wall_s too: not run again), the rest added.
    by_key = {(t["seed"], t["method"]): t for t in doc["trials"]}
    for t in kept:
        assert by_key[(t["seed"], t["method"])] == t
    # Under another scenario the same seeds are other trials: none of these would be kept.
    changed = load_scenario(_toml(tmp_path, "[protocol]\nd_x_mm = 35.0\n"))
    assert scenario_digest(changed) != doc["meta"]["scenario_digest"]


def _toml(tmp: Path, text: str) -> Path:
    path = tmp / "s.toml"
    path.write_text(text)
    return path


def test_resuming_from_a_file_that_is_not_a_sweep_is_refused(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "other.json"
    bad.write_text('{"rows": []}')
    assert main([*TABLE1, "--json", str(bad), "--resume"]) == 2
    assert "no 'trials' list" in capsys.readouterr().err
    bad.write_text("{not json")
    assert main([*TABLE1, "--json", str(bad), "--resume"]) == 2
    assert "not readable JSON" in capsys.readouterr().err
