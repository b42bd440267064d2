"""Equal footing: the gain sweep, its strict file, and the seeds it tunes on."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from server.cli import main
from server.experiments.cli import ALL
from server.experiments.gains import (
    DEFAULT_PATH,
    GainFigures,
    GainsFile,
    Tuning,
    best,
    dumps,
    load_gains,
    make,
)
from server.experiments.runner import Job
from server.experiments.scenario import (
    MAX_PER_RANGE,
    MAX_RANGES,
    MAX_SEED,
    SEED_SPAN,
    STREAM_BASE,
    Scenario,
    trial_seed,
    trials,
)
from server.experiments.sweep import job_key
from server.sim.task import component_seeds
from server.tables import ConfigError


def fig(gain: float, successes: int, reps: float, err: float | None = 1.0, n: int = 30):
    outcomes = {"succeeded": successes, **({"timed_out": n - successes} if successes < n else {})}
    return GainFigures(gain, n, successes, reps, err, outcomes)


def tuning(gains: list[float]) -> Tuning:
    return Tuning(scenario="default", scenario_digest="0" * 16, seed=1, trials_per_range=10,
                  gains=gains)  # fmt: skip


# -- the rule -------------------------------------------------------------------------------------


def test_best_is_highest_success_then_fewest_repetitions_then_error_then_smaller_gain() -> None:
    # Success first: 30/30 at 5.0 repetitions beats 29/30 at 3.0.
    assert best([fig(0.9, 29, 3.0), fig(0.6, 30, 5.0)]).gain == 0.6
    # Same success: fewer repetitions.
    assert best([fig(0.6, 30, 5.0), fig(0.9, 30, 3.5), fig(1.0, 30, 3.6)]).gain == 0.9
    # Same success and repetitions: lower mean error; no error at all ranks last.
    assert best([fig(0.8, 30, 4.0, 1.2), fig(0.9, 30, 4.0, 0.9)]).gain == 0.9
    assert best([fig(0.8, 30, 4.0, None), fig(0.9, 30, 4.0, 3.0)]).gain == 0.9
    # Tied on all three: the smaller gain, whichever order they come in.
    tied = [fig(0.9, 30, 4.0, 1.0), fig(0.7, 30, 4.0, 1.0), fig(0.8, 30, 4.0, 1.0)]
    assert best(tied).gain == best(tied[::-1]).gain == 0.7


# -- the file -------------------------------------------------------------------------------------


def _sample() -> GainsFile:
    sweep = {
        "paper": [fig(0.6, 30, 5.5, 2.1), fig(0.9, 30, 3.9, 2.4)],
        "lsq": [fig(0.6, 30, 5.2, 0.9), fig(0.9, 29, 3.5, 0.8)],
    }
    return make(sweep, tuning([0.6, 0.9]))


def test_the_file_round_trips(tmp_path: Path) -> None:
    g = _sample()
    assert g.gains == {"paper": 0.9, "lsq": 0.6}  # lsq: 30/30 at 0.6 beats 29/30 at 0.9
    path = tmp_path / "gains.toml"
    path.write_text(dumps(g))
    again = load_gains(path)
    assert again == g
    assert dumps(again) == path.read_text()


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "g.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda t: t.replace("[gains]\n", "[gains]\nbroydon = 0.7\n"), "unknown method 'broydon'"),
        (lambda t: t.replace("[tuning]\n", "[tuning]\nsead = 2\n"), "did you mean 'seed'"),
        (lambda t: t.replace("paper = 0.9", 'paper = "0.9"'), "must be a number"),
        (lambda t: t.replace("paper = 0.9", "paper = 0.6"), "make 0.9 the best"),
        (lambda t: t.replace("paper = 0.9", "paper = 2.0"), r"in \(0, 1.5\]"),
        (lambda t: t.replace('stream = "tuning"', 'stream = "evaluation"'), "tuning stream only"),
        (lambda t: t.replace("gains = [0.6, 0.9]", "gains = [0.6, 0.9, 1.0]"), "does not cover"),
        (lambda t: t.replace("successes = 29", "successes = 31"), "successes <= n"),
        (lambda t: t.replace("[gains]\n", "[gainz]\n"), "unknown key 'gainz'"),
        (
            lambda t: t.replace("[[sweep.paper]]", "[[sweep.lsq]]"),
            "no \\[\\[sweep.paper\\]\\] figures",
        ),
        (lambda t: t + "\n[[sweep.oracle]]\n", "missing key"),
        (lambda t: t.replace("[gains]", "[gains"), "not valid TOML"),
    ],
)
def test_the_file_is_loaded_strictly(tmp_path: Path, edit, match: str) -> None:
    text = dumps(_sample())
    bad = edit(text)
    assert bad != text
    with pytest.raises(ConfigError, match=match) as e:
        load_gains(_write(tmp_path, bad))
    assert str(tmp_path / "g.toml") in str(e.value)  # the message names the file


def test_a_missing_file_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such file"):
        load_gains(tmp_path / "none.toml")


def test_the_shipped_file_loads_and_has_every_method() -> None:
    g = load_gains(DEFAULT_PATH)
    assert set(g.gains) == set(ALL)
    assert g.tuning.stream == "tuning" and g.tuning.scenario == "default"
    assert all(best(g.sweep[m]).gain == k for m, k in g.gains.items())


# -- tuning and evaluation seeds ------------------------------------------------------------------


def test_tuning_seeds_are_disjoint_from_every_evaluation_seed() -> None:
    # By construction: the largest evaluation seed any --seed can give is below the first
    # tuning seed, and within a stream the mapping is one to one (spot-checked at its edges).
    top = trial_seed("evaluation", MAX_SEED, MAX_RANGES - 1, MAX_PER_RANGE - 1)
    assert top < SEED_SPAN <= STREAM_BASE["tuning"] == trial_seed("tuning", 0, 0, 0)
    edges = [(s, k, i) for s in (0, 1, MAX_SEED) for k in (0, 1, MAX_RANGES - 1)
             for i in (0, 1, MAX_PER_RANGE - 1)]  # fmt: skip
    assert len({trial_seed("evaluation", *e) for e in edges}) == len(edges)
    for bad in [(MAX_SEED + 1, 0, 0), (-1, 0, 0), (0, MAX_RANGES, 0), (0, 0, MAX_PER_RANGE)]:
        with pytest.raises(ValueError):
            trial_seed("evaluation", *bad)
    # And on drawn trials: the same --seed in the two streams shares no seed, no unknowns and
    # no world (the rig's component seeds come from the whole seed).
    sc = Scenario()
    ev, tu = trials(sc, 3, 1), trials(sc, 3, 1, stream="tuning")
    assert not {s.seed for s in ev} & {s.seed for s in tu}
    assert all(a.object_base_mm != b.object_base_mm for a, b in zip(ev, tu, strict=True))
    a, b = component_seeds(ev[0].seed), component_seeds(tu[0].seed)
    assert all(not np.array_equal(a[c].generate_state(4), b[c].generate_state(4)) for c in a)


def test_a_resumed_sweep_tells_trials_at_two_gains_apart() -> None:
    sc = Scenario()
    spec = trials(sc, 1, 1)[0]
    a, b = (Job(spec, "lsq", None, sc.protocol, k) for k in (0.6, 0.9))
    assert job_key(a, "d") != job_key(b, "d")


# -- the commands ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "args",
    [
        ["--gains", "0.5,abc"],
        ["--gains", "0,0.5"],
        ["--gains", "0.5,0.5"],
        ["--gains", "0.5,1.6"],
        ["--method", "nope"],
        ["--trials-per-range", "0"],
        ["--seed", str(MAX_SEED + 1)],
        ["--scenario", "/nonexistent.toml"],
    ],
)
def test_the_sweep_refuses_bad_input(args: list[str], tmp_path: Path, capsys) -> None:
    out = tmp_path / "g.toml"
    assert main(["experiment", "gains", "--out", str(out), *args]) == 2
    assert capsys.readouterr().err.startswith("graspd: ")
    assert not out.exists()


@pytest.mark.slow
def test_sweep_then_table1_reads_its_gains(tmp_path: Path, capsys) -> None:
    out, plots = tmp_path / "gains.toml", tmp_path / "plots"
    code = main(["experiment", "gains", "--method", "lsq,paper", "--gains", "0.6,0.9",
                 "--trials-per-range", "1", "--seed", "3", "--out", str(out),
                 "--plot", str(plots)])  # fmt: skip
    assert code == 0
    text = capsys.readouterr().out
    assert "lsq" in text and "the gain chosen" in text
    g = load_gains(out)
    assert set(g.gains) == {"lsq", "paper"} and g.tuning.seed == 3
    assert all(f.n == 3 for figs in g.sweep.values() for f in figs)  # 1 trial x 3 δ ranges
    assert (plots / "gains.png").stat().st_size > 10_000

    js = tmp_path / "t1.json"
    code = main(["experiment", "table1", "--method", "lsq,paper", "--trials-per-range", "1",
                 "--gains", str(out), "--json", str(js)])  # fmt: skip
    assert code == 0
    text = capsys.readouterr().out
    assert f"lsq K {g.gains['lsq']:g}" in text and f"from {out}" in text
    doc = json.loads(js.read_text())
    for row in doc["rows"]:
        assert row["gain"] == g.gains[row["method"]] and row["gain_from"] == str(out)
    assert doc["meta"]["gains"]["lsq"] == {"gain": g.gains["lsq"], "from": str(out)}
    tuned = {s.seed for s in trials(Scenario(), 1, 3, stream="tuning")}
    assert not tuned & {t["seed"] for t in doc["trials"]}

    # --gains without a method asked for; --gain with --gains: refused, nothing run.
    assert main(["experiment", "table1", "--method", "oracle", "--gains", str(out)]) == 2
    assert "no gain for oracle" in capsys.readouterr().err
    assert main(["experiment", "table1", "--gain", "0.7", "--gains", str(out)]) == 2


@pytest.mark.slow
def test_a_forced_gain_says_so(tmp_path: Path, capsys) -> None:
    js = tmp_path / "t1.json"
    code = main(["experiment", "table1", "--method", "broyden", "--trials-per-range", "1",
                 "--gain", "0.7", "--json", str(js)])  # fmt: skip
    assert code == 0
    assert "broyden K 0.7" in capsys.readouterr().out
    rows = json.loads(js.read_text())["rows"]
    assert {(r["gain"], r["gain_from"]) for r in rows} == {(0.7, "forced")}


@pytest.mark.slow
def test_disturbance_runs_at_the_shipped_gains_by_default(tmp_path: Path, capsys) -> None:
    js = tmp_path / "d.json"
    code = main(["experiment", "disturbance", "--method", "paper", "--kinds", "baseline",
                 "--trials-per-range", "1", "--json", str(js)])  # fmt: skip
    assert code == 0
    k = load_gains(DEFAULT_PATH).gains["paper"]
    assert f"paper / baseline K {k:g}" in capsys.readouterr().out
    rows = json.loads(js.read_text())["rows"]
    assert {(r["gain"], r["gain_from"]) for r in rows} == {(k, "scenarios/gains.toml")}


def test_the_default_is_the_shipped_file(capsys) -> None:
    from server.experiments.gains_cli import resolve_gains

    shipped = load_gains(DEFAULT_PATH)
    got = resolve_gains(list(ALL), Scenario(), None, None)
    assert got == {m: (shipped.gains[m], "scenarios/gains.toml") for m in ALL}
    # Another scenario than the one tuned on: used, with a note saying so.
    other = dataclasses.replace(
        Scenario(), protocol=dataclasses.replace(Scenario().protocol, d_x_mm=35.0)
    )
    resolve_gains(["lsq"], other, None, None)
    assert "tuned on another scenario" in capsys.readouterr().err
