"""Tables, JSON and plots of trial results, in the paper's layout."""

from __future__ import annotations

import platform
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from server.experiments.trial import TrialResult

# The paper's Table 1 (also in RIG.md): success, mean error (mm), mean repetitions; n = 20.
PAPER_TABLE1 = {
    (0.0, 5.0): (0.95, 1.8, 7.5),
    (13.0, 17.0): (0.60, 1.9, 6.2),
    (23.0, 27.0): (0.70, 2.3, 7.7),
}


def summarise(results: list[TrialResult]) -> dict[str, Any]:
    """Per δ range and method (and disturbance): n, success, errors, repetitions, time."""
    groups: dict[tuple[Any, ...], list[TrialResult]] = defaultdict(list)
    for r in results:
        groups[(tuple(r.delta_range), r.method, r.disturbance)].append(r)
    rows = []
    for (dr, method, dist), rs in sorted(groups.items(), key=lambda kv: str(kv[0])):
        errors = [r.error_mm for r in rs if r.error_mm is not None]
        rows.append(
            {
                "delta_range_deg": list(dr),
                "method": method,
                "disturbance": dist,
                "n": len(rs),
                "success_rate": sum(r.success for r in rs) / len(rs),
                "mean_error_mm": float(np.mean(errors)) if errors else None,
                "p95_error_mm": float(np.percentile(errors, 95)) if errors else None,
                "mean_repetitions": float(np.mean([r.repetitions for r in rs])),
                "wall_s": float(sum(r.wall_s for r in rs)),
                "outcomes": {o: sum(r.outcome == o for r in rs) for o in {r.outcome for r in rs}},
            }
        )
    return {"rows": rows}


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
        lines.append(f"{name:22}{n:>5}  {''.join(cells)}")
    lines.append("succ.: object held after the lift; err.: mean true distance (mm) from the")
    lines.append("gripper to the reference point when the loop stopped; rep.: mean repetitions.")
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
