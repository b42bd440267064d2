"""The experiment harness, on a few trials (the full runs are in the README)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from server.cli import main
from server.experiments.report import summarise
from server.experiments.runner import Job, run_jobs
from server.experiments.scenario import Scenario, load_scenario, sample_trial, trials
from server.experiments.trial import DISTURBANCES
from server.tables import ConfigError

pytestmark = pytest.mark.slow  # `make test-fast` leaves this file out


def test_table1_prints_the_papers_layout_and_writes_json(tmp_path: Path, capsys) -> None:
    out = tmp_path / "t1.json"
    code = main(
        ["experiment", "table1", "--trials-per-range", "1", "--method", "lsq,oracle",
         "--json", str(out), "--plot", str(tmp_path / "plots")]
    )  # fmt: skip
    assert code == 0
    text = capsys.readouterr().out
    assert "paper (published)" in text and "δ = 23°–27°" in text
    doc = json.loads(out.read_text())
    rows = doc["rows"]
    assert {tuple(r["delta_range_deg"]) for r in rows} == {(0, 5), (13, 17), (23, 27)}
    for r in rows:
        assert r["n"] == 1
        assert {
            "success_rate",
            "mean_error_mm",
            "p95_error_mm",
            "mean_repetitions",
            "wall_s",
        } <= set(r)
    assert len(doc["trials"]) == 6
    assert all(t["curve"] for t in doc["trials"])  # per-repetition true distances
    assert len(list((tmp_path / "plots").glob("approach_*.png"))) == 6


def test_every_method_runs_the_same_trials() -> None:
    sc = Scenario()
    spec = trials(sc, 1, 3)[1]
    jobs = [
        Job(spec, m, None, sc.protocol, 0.9) for m in ("paper", "adaptive", "broyden", "oracle")
    ]
    results = run_jobs(jobs)
    assert [r.method for r in results] == ["paper", "adaptive", "broyden", "oracle"]
    assert len({(r.seed, r.delta_deg) for r in results}) == 1
    for r in results:
        assert r.outcome in ("succeeded", "failed", "timed_out", "lost_target", "unreachable",
                             "faulted"), r  # fmt: skip
    assert results[1].success, results[1]  # ours, on an ordinary trial
    # Broyden spends its first three repetitions on exploratory moves.
    assert results[2].repetitions >= 4


def test_delta_ranges_are_set_by_the_stand() -> None:
    sc = Scenario()
    for dr in sc.protocol.delta_ranges_deg:
        for i in range(20):
            spec = sample_trial(i, 1000 + i, dr, sc.ranges)
            assert dr[0] <= spec.delta_deg <= dr[1]
            assert spec.head.stand.x_mm >= spec.object_base_mm[0]


@pytest.mark.parametrize("kind", DISTURBANCES)
def test_each_disturbance_is_survived_by_adaptive(kind: str) -> None:
    sc = Scenario()
    spec = trials(sc, 1, 5)[1]
    (r,) = run_jobs([Job(spec, "adaptive", kind, sc.protocol, 0.9)])
    assert r.disturbance == kind
    assert r.success, r


def test_scenario_file_overrides_and_refuses_unknown_keys(tmp_path: Path) -> None:
    good = tmp_path / "s.toml"
    good.write_text("[ranges]\nobject_z_mm = [30.0, 40.0]\n[protocol]\nd_x_mm = 35.0\n")
    sc = load_scenario(good)
    assert sc.ranges.object_z_mm == (30.0, 40.0) and sc.protocol.d_x_mm == 35.0
    assert sc.ranges.fx_px == Scenario().ranges.fx_px  # the rest keeps its defaults
    bad = tmp_path / "bad.toml"
    bad.write_text("[ranges]\nobject_zz_mm = [30.0, 40.0]\n")
    with pytest.raises(ConfigError, match="object_zz_mm"):
        load_scenario(bad)


def test_summary_counts_outcomes() -> None:
    sc = Scenario()
    spec = trials(sc, 1, 2)[0]
    results = run_jobs([Job(spec, "lsq", None, sc.protocol, 0.9)])
    (row,) = summarise(results)["rows"]
    assert row["n"] == 1 and sum(row["outcomes"].values()) == 1


def test_a_trial_is_a_function_of_its_seed_even_on_a_busy_machine() -> None:
    """The same trials twice, the second time with another process keeping a core busy:
    the per-trial results are identical (the cameras render when the loop looks)."""
    import asyncio
    import multiprocessing
    import time as _time

    from server.experiments.scenario import ProtocolConfig, Scenario, trials
    from server.experiments.trial import run_trial

    specs = trials(Scenario(), 2, seed=11)

    def results() -> list[dict]:
        out = []
        for spec in specs:
            r = asyncio.run(run_trial(spec, "lsq", ProtocolConfig(), gain=0.9)).as_dict()
            r.pop("wall_s")
            out.append(r)
        return out

    quiet = results()
    burner = multiprocessing.get_context("spawn").Process(target=_burn, args=(30.0,))
    burner.start()
    try:
        _time.sleep(0.5)
        busy = results()
    finally:
        burner.terminate()
        burner.join(5)
    assert all(r["outcome"] != "error" for r in quiet), quiet
    assert busy == quiet


def _burn(seconds: float) -> None:
    import time as _time

    end = _time.monotonic() + seconds
    while _time.monotonic() < end:
        pass
