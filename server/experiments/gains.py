"""Equal footing: each method's proportional gain K (eq 8, K_x = K_y = K_z), tuned.

``graspd experiment gains`` runs every method at every gain of a list on the same trials of
the tuning stream (``scenario.trials(..., stream="tuning")``: seeds that no table1 or
disturbance trial can have), pools each (method, gain) over the δ ranges into
``GainFigures`` and keeps per method the gain that ``best`` ranks first. The result is a
strict TOML file (``dumps``, ``load_gains``): the chosen gains, how they were tuned, and
every figure they were chosen from, checked again on loading.
"""

from __future__ import annotations

import json
import math
import os
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from server.experiments.cli import ALL
from server.experiments.trial import TrialResult
from server.tables import ConfigError, Invalid, convert, read_toml

DEFAULT_PATH = Path(__file__).resolve().parents[2] / "scenarios" / "gains.toml"
"""The gains the project measured on the default (paper) scenario; table1 and disturbance
read it unless given --gains FILE or --gain K."""
MAX_GAIN = 1.5
"""Beyond about 2 eq 8 overshoots by more than it corrects: no gain worth tuning."""
RULE = (
    "highest success rate, then fewest mean repetitions, then lowest mean error, then the"
    " smaller gain"
)
"""How ``best`` ranks; the smaller gain last, as the one with more margin of stability."""


def check_gain(k: float, what: str = "gain") -> None:
    if not (isinstance(k, int | float) and 0 < k <= MAX_GAIN):
        raise ValueError(f"{what} must be in (0, {MAX_GAIN}], not {k!r}")


@dataclass(frozen=True)
class GainFigures:
    """One method at one gain, over all the tuning trials (every δ range pooled)."""

    gain: float
    n: int
    successes: int
    mean_repetitions: float
    mean_error_mm: float | None = None
    """None: no trial reached a look whose error could be scored."""
    outcomes: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        check_gain(self.gain)
        if self.n < 1 or not 0 <= self.successes <= self.n:
            raise ValueError(f"gain {self.gain}: need 0 <= successes <= n and n >= 1")
        if self.outcomes and sum(self.outcomes.values()) != self.n:
            raise ValueError(f"gain {self.gain}: outcomes do not add up to n = {self.n}")

    @property
    def success_rate(self) -> float:
        return self.successes / self.n


def rank(f: GainFigures) -> tuple[float, float, float, float]:
    """``RULE`` as a sort key (smallest first)."""
    err = math.inf if f.mean_error_mm is None else f.mean_error_mm
    return (-f.success_rate, f.mean_repetitions, err, f.gain)


def best(figures: Iterable[GainFigures]) -> GainFigures:
    return min(figures, key=rank)


def figures(results: Iterable[TrialResult]) -> dict[str, list[GainFigures]]:
    """Per method (in ``ALL``'s order), its figures at each gain it ran with (increasing)."""
    groups: dict[tuple[str, float], list[TrialResult]] = defaultdict(list)
    for r in results:
        if r.gain is None:
            raise ValueError(f"trial {r.seed} ({r.method}) has no gain")
        groups[(r.method, r.gain)].append(r)
    out: dict[str, list[GainFigures]] = defaultdict(list)
    order = {m: i for i, m in enumerate(ALL)}  # the tables' order of methods
    for (method, gain), rs in sorted(groups.items(), key=lambda kv: (order[kv[0][0]], kv[0][1])):
        errors = [r.error_mm for r in rs if r.error_mm is not None]
        outcomes: dict[str, int] = defaultdict(int)
        for r in rs:
            outcomes[r.outcome] += 1
        out[method].append(
            GainFigures(
                gain=gain,
                n=len(rs),
                successes=sum(r.success for r in rs),
                mean_repetitions=sum(r.repetitions for r in rs) / len(rs),
                mean_error_mm=sum(errors) / len(errors) if errors else None,
                outcomes=dict(sorted(outcomes.items())),
            )
        )
    return dict(out)


@dataclass(frozen=True)
class Tuning:
    """How the gains were tuned (documentation, and checked against the figures)."""

    scenario: str
    """The --scenario file the trials were drawn under, or "default"."""
    scenario_digest: str
    """``sweep.scenario_digest`` of that scenario."""
    seed: int
    trials_per_range: int
    gains: list[float]
    """The gains every method ran at."""
    stream: str = "tuning"
    rule: str = RULE
    command: str = ""
    wall_s: float | None = None

    def __post_init__(self) -> None:
        if self.stream != "tuning":
            raise ValueError("gains are tuned on the tuning stream only (stream = 'tuning')")
        if not self.gains or len(set(self.gains)) != len(self.gains):
            raise ValueError("gains must list each gain once")
        for k in self.gains:
            check_gain(k)


@dataclass(frozen=True)
class GainsFile:
    gains: dict[str, float]
    """Method -> its tuned K."""
    tuning: Tuning
    sweep: dict[str, list[GainFigures]]
    """Method -> its figures at every gain of ``tuning.gains``."""

    def __post_init__(self) -> None:
        for method, k in self.gains.items():
            if method not in ALL:
                raise ValueError(f"unknown method {method!r} in [gains]; choose from {ALL}")
            check_gain(k, f"the gain of {method}")
            figs = self.sweep.get(method)
            if not figs:
                raise ValueError(f"no [[sweep.{method}]] figures for the gain of {method}")
            if sorted(f.gain for f in figs) != sorted(self.tuning.gains):
                raise ValueError(f"[[sweep.{method}]] does not cover the gains of [tuning]")
            if best(figs).gain != k:
                chosen = best(figs).gain
                raise ValueError(
                    f"the gain of {method} is {k}, but its figures make {chosen} the best"
                    f" ({self.tuning.rule}): give --gain K to force a gain instead"
                )
        extra = set(self.sweep) - set(self.gains)
        if extra:
            raise ValueError(f"figures for method(s) {sorted(extra)} without a gain in [gains]")


def make(sweep: dict[str, list[GainFigures]], tuning: Tuning) -> GainsFile:
    return GainsFile({m: best(f).gain for m, f in sweep.items()}, tuning, sweep)


def load_gains(path: str | os.PathLike[str]) -> GainsFile:
    """A gains file, strictly (unknown keys, wrong types, figures that do not support the
    chosen gains: ConfigError naming the file and the key)."""
    try:
        return convert(GainsFile, read_toml(path))
    except Invalid as e:
        raise ConfigError(path, str(e)) from None


def _value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)  # round-trips exactly through TOML
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{json.dumps(k)} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"no TOML for {v!r}")


def dumps(g: GainsFile) -> str:
    """The file ``load_gains`` reads back to an equal ``GainsFile``."""
    lines = [
        "# Each method's proportional gain K (eq 8, K_x = K_y = K_z), tuned on trials of the",
        "# tuning stream (never an evaluation trial) by `graspd experiment gains`; table1 and",
        "# disturbance read it (--gains FILE). Written by the sweep: re-run it, do not edit.",
        "",
        "[gains]",
        *(f"{m} = {_value(k)}" for m, k in g.gains.items()),
        "",
        "[tuning]",
    ]
    t = g.tuning
    for key in ("scenario", "scenario_digest", "stream", "seed", "trials_per_range", "gains"):
        lines.append(f"{key} = {_value(getattr(t, key))}")
    lines.append(f"rule = {_value(t.rule)}")
    lines.append(f"command = {_value(t.command)}")
    if t.wall_s is not None:
        lines.append(f"wall_s = {_value(round(t.wall_s, 1))}")
    for method, figs in g.sweep.items():
        for f in figs:
            lines += ["", f"[[sweep.{method}]]", f"gain = {_value(f.gain)}", f"n = {f.n}"]
            lines.append(f"successes = {f.successes}")
            lines.append(f"mean_repetitions = {_value(f.mean_repetitions)}")
            if f.mean_error_mm is not None:
                lines.append(f"mean_error_mm = {_value(f.mean_error_mm)}")
            lines.append(f"outcomes = {_value(f.outcomes)}")
    return "\n".join(lines) + "\n"


def table(g: GainsFile) -> str:
    """The sweep as text: per method and gain, success, repetitions and error; * the best."""
    head = f"{'method':10} {'K':>5} {'n':>5} {'success':>8} {'rep.':>6} {'err. mm':>8}  other"
    lines = [head]
    for method, figs in g.sweep.items():
        for f in figs:
            mark = "*" if f.gain == g.gains[method] else " "
            err = "-" if f.mean_error_mm is None else f"{f.mean_error_mm:.2f}"
            other = ", ".join(f"{k} {v}" for k, v in f.outcomes.items() if k != "succeeded")
            lines.append(
                f"{method:10} {f.gain:>4g}{mark} {f.n:>5} {f.success_rate * 100:7.1f}%"
                f" {f.mean_repetitions:6.2f} {err:>8}  {other or '-'}"
            )
    lines.append(f"*: the gain chosen ({g.tuning.rule})")
    return "\n".join(lines)
