"""``graspd experiment gains``, and the gains table1 and disturbance run each method at."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from server.experiments.cli import Subparsers, _methods

DEFAULT_GAINS = "0.3,0.4,0.5,0.6,0.7,0.8,0.9,1.0"
DEFAULT_SHOWN = "scenarios/gains.toml"
"""How rows name the default file (not this machine's absolute path)."""


def add_gains_parser(kinds: Subparsers[argparse.ArgumentParser], parents: list[Any]) -> None:
    text = (
        "tune the proportional gain K of eq 8 per method, on tuning trials no evaluation"
        " draws; the best gain per method to a TOML file"
    )
    k = kinds.add_parser("gains", parents=parents, help=text, description=text)
    k.add_argument("--method", default="all", help="comma-separated methods, or all (default)")
    k.add_argument(
        "--gains", default=DEFAULT_GAINS, metavar="K,K,...", help=f"default {DEFAULT_GAINS}"
    )
    k.add_argument("--seed", type=int, default=1, help="of the tuning stream (default 1)")
    k.add_argument("--trials-per-range", type=int, default=10, metavar="N")
    k.add_argument("--scenario", metavar="FILE", help="TOML overriding ranges and protocol")
    k.add_argument("--workers", type=int, default=1, metavar="K", help="local worker processes")
    k.add_argument("--out", metavar="FILE", help="write the gains file here (default: stdout)")
    k.add_argument("--plot", metavar="DIR", help="write gains.png (success, repetitions vs K)")
    k.set_defaults(func=main_gains)


def _gain_list(text: str) -> list[float]:
    from server.experiments.gains import check_gain

    try:
        gains = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"--gains must be comma-separated numbers, not {text!r}") from None
    if not gains or len(set(gains)) != len(gains):
        raise ValueError(f"--gains must list each gain once, not {text!r}")
    for g in gains:
        check_gain(g, "every gain of --gains")
    return sorted(gains)


def main_gains(args: argparse.Namespace) -> int:
    from server.experiments.args import run_size_ok
    from server.experiments.gains import Tuning, dumps, figures, make, table
    from server.experiments.runner import Job, iter_local
    from server.experiments.scenario import Scenario, load_scenario
    from server.experiments.scenario import trials as draw
    from server.experiments.sweep import scenario_digest
    from server.tables import ConfigError

    if not run_size_ok(args.trials_per_range, args.workers, args.seed):
        return 2
    try:
        gains = _gain_list(args.gains)
        scenario = load_scenario(args.scenario) if args.scenario else Scenario()
    except (ValueError, ConfigError) as e:
        print(f"graspd: {e}", file=sys.stderr)
        return 2
    try:
        methods = _methods(args.method)
    except SystemExit as e:  # its message, but the exit code of every other bad argument
        print(e, file=sys.stderr)
        return 2
    specs = draw(scenario, args.trials_per_range, args.seed, stream="tuning")
    # Every method at every gain on the same trials: only K differs between two cells.
    jobs = [
        Job(s, m, None, scenario.protocol, k, "sweep")
        for k in gains
        for s in specs
        for m in methods
    ]
    results: list[Any] = [None] * len(jobs)
    t0 = last = time.monotonic()
    done = 0
    try:
        for i, r in iter_local(jobs, args.workers, chunk=1):
            results[i] = r
            done += 1
            now = time.monotonic()
            if done == len(jobs) or now - last >= 10.0:
                last = now
                rate = done / max(now - t0, 1e-9)
                print(f"{done}/{len(jobs)} trials, {rate:.1f}/s", file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        print(f"graspd: interrupted: {done} of {len(jobs)} trials done", file=sys.stderr)
        return 130
    wall = time.monotonic() - t0
    command = (
        f"graspd experiment gains --method {','.join(methods)} --gains"
        f" {','.join(f'{k:g}' for k in gains)} --seed {args.seed} --trials-per-range"
        f" {args.trials_per_range}" + (f" --scenario {args.scenario}" if args.scenario else "")
    )
    tuning = Tuning(
        scenario=args.scenario or "default",
        scenario_digest=scenario_digest(scenario),
        seed=args.seed,
        trials_per_range=args.trials_per_range,
        gains=gains,
        command=command,
        wall_s=wall,
    )
    result = make(figures(results), tuning)
    print(table(result))
    print(f"{len(jobs)} trials in {wall:.0f} s with {args.workers} worker(s)")
    text = dumps(result)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text)
        print(f"wrote {args.out}")
    else:
        print()
        print(text, end="")
    if args.plot:
        from server.experiments.gains_plot import plot_gains

        print(f"wrote {plot_gains(result, Path(args.plot))}")
    return 0


def resolve_gains(
    methods: list[str], scenario: Any, path: str | None, forced: float | None
) -> dict[str, tuple[float, str]]:
    """Each method's K and where it came from: ``forced`` on every method ("forced"), else
    the gains file ``path`` (default: the project's measured one). ValueError: a clear
    message (the file cannot be used, or has no gain for a method asked for)."""
    from server.experiments.gains import DEFAULT_PATH, check_gain, load_gains
    from server.experiments.sweep import scenario_digest
    from server.tables import ConfigError

    if forced is not None:
        if path is not None:
            raise ValueError("give one of --gain K (forced on every method) and --gains FILE")
        check_gain(forced, "--gain")
        return {m: (forced, "forced") for m in methods}
    shown = path if path is not None else DEFAULT_SHOWN
    try:
        tuned = load_gains(path if path is not None else DEFAULT_PATH)
    except ConfigError as e:
        hint = (
            ""
            if path is not None
            else " (tune with `graspd experiment gains --out FILE`, then give --gains FILE;"
            " or force one gain with --gain K)"
        )
        raise ValueError(f"{e}{hint}") from None
    missing = [m for m in methods if m not in tuned.gains]
    if missing:
        raise ValueError(f"{shown} has no gain for {', '.join(missing)}: tune it, or give --gain K")
    if tuned.tuning.scenario_digest != scenario_digest(scenario):
        print(
            f"graspd: note: the gains in {shown} were tuned on another scenario"
            f" ({tuned.tuning.scenario}, digest {tuned.tuning.scenario_digest})",
            file=sys.stderr,
        )
    return {m: (tuned.gains[m], shown) for m in methods}
