"""Tables, JSON and plots of trial results, in the paper's layout."""

from __future__ import annotations

import platform
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from server.experiments.stats import bootstrap_mean, mcnemar, wilcoxon, wilson
from server.experiments.trial import TrialResult

BASELINE = "paper"
"""The method every other is tested against, trial for trial."""
BOOTSTRAP_SEED = 20260
"""The bootstrap's own seed: a summary is a function of its trials alone."""

# The paper's Table 1 (also in docs/rig.md): success, mean error (mm), mean repetitions; n = 20.
PAPER_TABLE1 = {
    (0.0, 5.0): (0.95, 1.8, 7.5),
    (13.0, 17.0): (0.60, 1.9, 6.2),
    (23.0, 27.0): (0.70, 2.3, 7.7),
}


def summarise(results: list[TrialResult]) -> dict[str, Any]:
    """Per δ range and method (and disturbance): n, success with its Wilson interval, mean
    error and repetitions with bootstrap intervals, every outcome by cause, and paired tests
    against the paper's method on the same trials (McNemar for success, Wilcoxon for error
    and repetitions; None where the paper's method did not run those trials)."""
    groups: dict[tuple[Any, ...], list[TrialResult]] = defaultdict(list)
    for r in results:
        groups[(tuple(r.delta_range), r.method, r.disturbance)].append(r)
    rows = []
    for (dr, method, dist), rs in sorted(groups.items(), key=lambda kv: str(kv[0])):
        errors = [r.error_mm for r in rs if r.error_mm is not None]
        rng = np.random.default_rng(BOOTSTRAP_SEED)
        success = wilson(sum(r.success for r in rs), len(rs))
        error = bootstrap_mean([r.error_mm for r in rs if r.error_mm is not None], rng)
        reps = bootstrap_mean([float(r.repetitions) for r in rs], rng)
        rows.append(
            {
                "delta_range_deg": list(dr),
                "method": method,
                "disturbance": dist,
                "n": len(rs),
                "success_rate": success.value,
                "success_ci95": [success.low, success.high],
                "mean_error_mm": error.value if errors else None,
                "mean_error_ci95": [error.low, error.high] if errors else None,
                "p95_error_mm": float(np.percentile(errors, 95)) if errors else None,
                "mean_repetitions": reps.value,
                "mean_repetitions_ci95": [reps.low, reps.high],
                "wall_s": float(sum(r.wall_s for r in rs)),
                "outcomes": {o: sum(r.outcome == o for r in rs) for o in {r.outcome for r in rs}},
                "vs_paper": _paired(rs, groups.get((dr, BASELINE, dist), [])),
                "gain": _one({r.gain for r in rs}),
                "gain_from": _one({r.gain_from for r in rs}),
            }
        )
    return {"rows": rows, "baseline": BASELINE}


def _one(values: set[Any]) -> Any:
    """What the row's trials share (their gain K, where it came from); None if they differ."""
    return values.pop() if len(values) == 1 else None


def _paired(ours: list[TrialResult], theirs: list[TrialResult]) -> dict[str, Any] | None:
    """p-values of ``ours`` against ``theirs`` on the trials both ran (paired by seed)."""
    if not theirs or ours is theirs or ours[0].method == theirs[0].method:
        return None
    by_seed = {r.seed: r for r in theirs}
    pairs = [(a, by_seed[a.seed]) for a in ours if a.seed in by_seed]
    if not pairs:
        return None

    def err(r: TrialResult) -> float:
        return r.error_mm if r.error_mm is not None else float("nan")

    return {
        "pairs": len(pairs),
        "p_success": mcnemar([a.success for a, _ in pairs], [b.success for _, b in pairs]),
        "p_error": wilcoxon([err(a) for a, _ in pairs], [err(b) for _, b in pairs]),
        "p_repetitions": wilcoxon(
            [float(a.repetitions) for a, _ in pairs], [float(b.repetitions) for _, b in pairs]
        ),
    }


def intervals_table(summary: dict[str, Any]) -> str:
    """Each row with its 95 % intervals and its paired p-values against the paper's method
    on the same trials (success: McNemar; error and repetitions: Wilcoxon signed-rank)."""
    lines = [
        f"{'method':16} {'K':>4} {'K from':20} {'δ range':>9} {'n':>4}  {'success [95 % CI]':>20}  "
        f"{'error mm [95 % CI]':>21}  {'repetitions [95 % CI]':>22}  "
        f"{'p succ.':>7} {'p err.':>7} {'p rep.':>7}  other outcomes"
    ]
    for r in summary["rows"]:
        name = r["method"] if r["disturbance"] is None else f"{r['method']}/{r['disturbance']}"
        lo, hi = r["success_ci95"]
        succ = f"{r['success_rate'] * 100:5.1f} [{lo * 100:4.1f}, {hi * 100:5.1f}]"
        if r["mean_error_mm"] is not None:
            elo, ehi = r["mean_error_ci95"]
            err = f"{r['mean_error_mm']:5.2f} [{elo:5.2f}, {ehi:5.2f}]"
        else:
            err = "-"
        rlo, rhi = r["mean_repetitions_ci95"]
        rep = f"{r['mean_repetitions']:5.2f} [{rlo:5.2f}, {rhi:5.2f}]"
        vs = r.get("vs_paper")
        ps = ("{:7.3g} {:7.3g} {:7.3g}".format(vs["p_success"], vs["p_error"],
                                                vs["p_repetitions"])
              if vs else f"{'-':>7} {'-':>7} {'-':>7}")  # fmt: skip
        other = ", ".join(f"{k} {v}" for k, v in sorted(r["outcomes"].items()) if k != "succeeded")
        dr = "{:g}-{:g}°".format(*r["delta_range_deg"])
        gain = "-" if r.get("gain") is None else f"{r['gain']:g}"
        source = r.get("gain_from") or "-"
        lines.append(
            f"{name:16} {gain:>4} {source:20} {dr:>9} {r['n']:>4}  {succ:>20}  {err:>21}  "
            f"{rep:>22}  {ps}  {other or '-'}"
        )
    return "\n".join(lines)


def _cell(row: dict[str, Any] | None) -> str:
    if row is None:
        return f"{'':>22}"
    err = row["mean_error_mm"]
    e = f"{err:5.2f}" if err is not None else "   - "
    return f"{row['success_rate'] * 100:5.0f} % {e} {row['mean_repetitions']:5.1f}  "


def table(summary: dict[str, Any], title: str = "Table 1") -> str:
    rows = summary["rows"]
    ranges = sorted({tuple(r["delta_range_deg"]) for r in rows})
    methods: list[tuple[str, str | None]] = []
    for r in rows:
        key = (r["method"], r["disturbance"])
        if key not in methods:
            methods.append(key)
    order = {"paper": 0, "lsq": 1, "adaptive": 2, "broyden": 3, "oracle": 4}
    methods.sort(key=lambda k: (str(k[1]), order.get(k[0], 9)))
    head = "".join(f"δ = {a:g}°–{b:g}°".center(24) for a, b in ranges)
    sub = "".join(f"{'succ.':>7} {'err.':>5} {'rep.':>5}  " for _ in ranges)
    lines = [title, f"{'':22}{'n':>5}  {head}", f"{'':22}{'':>5}  {sub}"]
    paper_cells = "".join(
        f"{PAPER_TABLE1[r][0] * 100:5.0f} % {PAPER_TABLE1[r][1]:5.2f} {PAPER_TABLE1[r][2]:5.1f}  "
        if r in PAPER_TABLE1
        else " " * 24
        for r in ranges
    )
    lines.append(f"{'paper (published)':22}{20:>5}  {paper_cells}")
    for method, dist in methods:
        cells = []
        n = 0
        for dr in ranges:
            row = next(
                (
                    r
                    for r in rows
                    if tuple(r["delta_range_deg"]) == dr
                    and r["method"] == method
                    and r["disturbance"] == dist
                ),
                None,
            )
            n = max(n, row["n"]) if row else n
            cells.append(_cell(row))
        name = method if dist is None else f"{method} / {dist}"
        gains = {r.get("gain") for r in rows if r["method"] == method and r["disturbance"] == dist}
        gain = gains.pop() if len(gains) == 1 else None
        name = f"{name} K {gain:g}" if gain is not None else name
        lines.append(f"{name:22}{n:>5}  {''.join(cells)}")
    lines.append("succ.: object held after the lift; err.: mean true distance (mm) from the")
    lines.append("gripper to the reference point when the loop stopped; rep.: mean repetitions;")
    sources = sorted({str(r.get("gain_from")) for r in rows})
    lines.append(f"K: the proportional gain of eq 8 the method ran with, from {', '.join(sources)}")
    lines.append("(forced: --gain K on every method; else the tuned gains file).")
    return "\n".join(lines)


def machine() -> dict[str, Any]:
    import os

    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
    }


def plot_curves(results: list[TrialResult], directory: Path) -> list[Path]:
    """Approach curves like the paper's Fig. 10: per-axis distance to the reference point
    against repetition, one figure per δ range and method (every trial a thin line)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory.mkdir(parents=True, exist_ok=True)
    groups: dict[tuple[Any, ...], list[TrialResult]] = defaultdict(list)
    for r in results:
        groups[(tuple(r.delta_range), r.method, r.disturbance)].append(r)
    out = []
    for (dr, method, dist), rs in sorted(groups.items(), key=lambda kv: str(kv[0])):
        fig, axes = plt.subplots(1, 3, figsize=(11, 3.2), sharey=True)
        for k, (ax, name) in enumerate(zip(axes, "xyz", strict=True)):
            for r in rs:
                if r.curve:
                    ys = [c[k] for c in r.curve]
                    ax.plot(range(1, len(ys) + 1), ys, lw=0.8, alpha=0.5)
            ax.axhline(1.0, color="k", ls="--", lw=0.8)
            ax.set_title(f"|Δ{name}| to the reference point")
            ax.set_xlabel("repetition")
            ax.set_yscale("symlog", linthresh=1.0)
        axes[0].set_ylabel("mm")
        label = f"{method}" + (f", {dist}" if dist else "")
        fig.suptitle(f"Approach, δ = {dr[0]:g}°–{dr[1]:g}°, {label} (n = {len(rs)})")
        fig.tight_layout()
        name = f"approach_{method}{'_' + dist if dist else ''}_{dr[0]:g}-{dr[1]:g}.png"
        path = directory / name
        fig.savefig(path, dpi=90)
        plt.close(fig)
        out.append(path)
    return out
