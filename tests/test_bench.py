"""``graspd bench --quick``: every section measured, on the same frames; no speed asserted."""

from __future__ import annotations

import argparse
import contextlib
import io
import json
from pathlib import Path
from typing import Any

import pytest

from server.bench.cli import add_bench_parser
from server.bench.vision import METHODS

pytestmark = pytest.mark.slow  # `make test-fast` leaves this file out


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="graspd")
    add_bench_parser(parser.add_subparsers(dest="command", required=True), [])
    return parser


def _positive(d: dict[str, Any], *keys: str) -> None:
    for k in keys:
        assert isinstance(d[k], int | float) and d[k] > 0, (k, d[k])


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], str]:
    pytest.importorskip("skimage")
    path = tmp_path_factory.mktemp("bench") / "bench.json"
    argv = ["bench", "--quick", "--repeat", "2", "--scenes", "2", "--json", str(path)]
    args = _parser().parse_args([*argv, "--trials", "1", "--workers", "1,2"])
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert args.func(args) == 0
    return json.loads(Path(path).read_text()), out.getvalue()


def test_every_section_has_positive_figures(quick: tuple[dict[str, Any], str]) -> None:
    r, stdout = quick
    m = r["machine"]
    assert m["cores"] >= 1 and m["cpu"] and m["opencv"] and m["scikit_image"]
    assert len(m["load_average"]) == 3 and m["load_by_section"]

    seg = r["segmentation"]
    for part in (seg, seg["single_thread"]):
        assert set(part["methods"]) == set(METHODS)
        for s in part["methods"].values():
            _positive(s, "median_ms", "p90_ms", "p99_ms", "ratio_to_floor", "samples")
        assert isinstance(part["target"]["met"], bool)  # reported, not required
    _positive(
        seg["profile"]["stages"]["per_image_ms"],
        "extract",
        "segment",
        "tile means and maxima",
    )
    assert seg["profile"]["functions"]

    est = r["estimate"]
    for k in ("paper", "lsq", "adaptive", "approach_step"):
        _positive(est[k], "median_us", "p90_us")

    fast = r["end_to_end"]["time_scale_0"]
    _positive(fast["per_grasp"], "median_s")
    _positive(fast["bring_up"], "median_s")
    assert all(g["repetitions"] >= 1 for g in fast["grasps"])
    if "per_repetition" in fast:  # a grasp of one repetition has no interval
        _positive(fast["per_repetition"], "median_s")
        _positive(fast, "loop_hz")
    assert r["end_to_end"]["time_scale_1"]["skipped"]  # --quick
    assert r["end_to_end"]["time_to_lift"]["skipped"]

    sizes = r["growth"]["image_size"]
    assert [(g["width"], g["height"]) for g in sizes] == [(384, 288), (768, 576), (1536, 1152)]
    for g in sizes:
        _positive(g["ours"], "median_ms")
        _positive(g["floor"], "median_ms")
        _positive(g, "ours_ms_per_megapixel")
    exps = r["growth"]["experiments"]
    assert [(e["trials"], e["workers"]) for e in exps] == [(1, 1), (1, 2)]
    for e in exps:
        _positive(e, "wall_s", "per_trial_s", "trials_per_s")

    assert "target (issue 17)" in stdout and "Estimate and control step" in stdout


def test_all_segmenters_saw_the_same_frames(quick: tuple[dict[str, Any], str]) -> None:
    r, _ = quick
    seg = r["segmentation"]
    assert seg["frames_digest"] == r["frames"]["digest"]
    n = r["frames"]["pairs"]
    counts = {k: v["blobs_per_pair"] for k, v in seg["methods"].items()}
    assert all(len(c) == n for c in counts.values())
    for i in range(n):
        for side in (0, 1):
            ours = counts["ours"][i][side]
            assert ours >= 4  # two stripes, the object, the distractor
            for k in METHODS:
                assert abs(counts[k][i][side] - ours) <= 1, (k, i, side, counts)
    # The gripper and the object were in view of both cameras.
    assert all(all(f) for f in seg["features_found"])


def test_bad_arguments_are_refused(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        _parser().parse_args(["bench", "--workers", "0"])
    args = _parser().parse_args(["bench", "--repeat", "0"])
    assert args.func(args) == 2
    assert "--repeat" in capsys.readouterr().err


def test_time_to_lift_at_real_speed_with_each_phase_and_the_motions_limit() -> None:
    from server.bench.speed import PHASES, lines, time_to_lift

    r = time_to_lift(1)
    assert [g["session_grasp"] for g in r["grasps"]] == [1, 2]
    for kind in ("cold", "warm"):
        f = r[kind]
        assert f["lifted"] == 1, r["grasps"]
        g = next(g for g in r["grasps"] if g["session_grasp"] == (1 if kind == "cold" else 2))
        # The phases tile the time from the request to the lift; the motions fit inside it.
        assert sum(g["phases_s"].values()) == pytest.approx(g["to_lift_s"], abs=0.05)
        assert 0 < g["motion_s"] <= g["to_lift_s"]
        assert set(f["phase_share"]) == set(PHASES)
        assert g["phases_s"]["ballistic"] > 0 and g["phases_s"]["lift"] > 0
    cold, warm = (next(g for g in r["grasps"] if g["session_grasp"] == k) for k in (1, 2))
    assert cold["phases_s"]["searching"] > 0 and warm["phases_s"]["searching"] < 0.1
    text = "\n".join(lines(r))
    assert "cold: 1/1 lifted" in text and "warm: 1/1 lifted" in text
