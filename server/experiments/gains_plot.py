"""The gain sweep's figure: success and mean repetitions against K, one curve per method."""

from __future__ import annotations

from pathlib import Path

from server.experiments.gains import GainsFile
from server.experiments.stats import wilson


def plot_gains(g: GainsFile, directory: Path) -> Path:
    """``directory/gains.png``: success (Wilson 95 % bars) and mean repetitions against K;
    each method's chosen gain ringed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory.mkdir(parents=True, exist_ok=True)
    fig, (ax_s, ax_r) = plt.subplots(1, 2, figsize=(11, 4))
    step = (
        min(b - a for a, b in zip(g.tuning.gains, g.tuning.gains[1:], strict=False))
        if len(g.tuning.gains) > 1
        else 0.1
    )
    for j, (method, figs) in enumerate(g.sweep.items()):
        # Each method's points a little apart, so that the intervals do not hide each other.
        dodge = (j - (len(g.sweep) - 1) / 2) * 0.06 * step
        ks = [f.gain + dodge for f in figs]
        cis = [wilson(f.successes, f.n) for f in figs]
        rate = [100 * c.value for c in cis]
        bars = [[100 * (c.value - c.low) for c in cis], [100 * (c.high - c.value) for c in cis]]
        line = ax_s.errorbar(ks, rate, yerr=bars, marker="o", ms=4, capsize=2, label=method)
        reps = [f.mean_repetitions for f in figs]
        ax_r.plot(ks, reps, marker="o", ms=4, color=line[0].get_color(), label=method)
        chosen = next(f for f in figs if f.gain == g.gains[method])
        ring = {"s": 120, "facecolors": "none", "edgecolors": line[0].get_color(), "lw": 1.5}
        ax_s.scatter([chosen.gain + dodge], [100 * chosen.success_rate], **ring)
        ax_r.scatter([chosen.gain + dodge], [chosen.mean_repetitions], **ring)
    n = next(iter(g.sweep.values()))[0].n
    ax_s.set(xlabel="K (eq 8)", ylabel="success, % (95 % CI)", title=f"Success (n = {n} per point)")
    ax_r.set(xlabel="K (eq 8)", ylabel="mean repetitions", title="Repetitions")
    ax_s.set_ylim(top=101)
    ax_r.set_ylim(bottom=0)
    ax_r.legend()
    fig.suptitle(
        f"Gain sweep on the tuning trials (scenario {g.tuning.scenario}, seed {g.tuning.seed});"
        " ringed: the gain chosen"
    )
    fig.tight_layout()
    path = directory / "gains.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
