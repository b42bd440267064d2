"""``graspd experiment table1 | disturbance``."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

Subparsers = argparse._SubParsersAction  # argparse has no public name for it

ALL = ("paper", "lsq", "adaptive", "broyden", "oracle")


def add_experiment_parser(sub: Subparsers[argparse.ArgumentParser], parents: list[Any]) -> None:
    p = sub.add_parser(
        "experiment",
        parents=parents,
        help="reproduce the paper's Table 1 on the simulated rig; disturbance runs",
    )
    kinds = p.add_subparsers(dest="experiment", required=True, metavar="EXPERIMENT")
    for name, text in (
        ("table1", "the paper's protocol, every method on the same trials"),
        ("disturbance", "the same trials, the rig disturbed in the middle of the approach"),
    ):
        k = kinds.add_parser(name, parents=parents, help=text, description=text)
        k.add_argument("--trials-per-range", type=int, default=20, metavar="N")
        k.add_argument("--seed", type=int, default=1)
        k.add_argument(
            "--method",
            default="all",
            help=f"comma-separated subset of {','.join(ALL)}, or all (default)",
        )
        k.add_argument("--scenario", metavar="FILE", help="TOML overriding ranges and protocol")
        k.add_argument("--json", metavar="PATH", help="write summary and every trial here")
        k.add_argument("--plot", metavar="DIR", help="write approach curves (PNG) here")
        k.add_argument("--workers", type=int, default=1, metavar="K")
        if name == "disturbance":
            k.add_argument(
                "--kinds", default="all", help="comma-separated disturbances, or all (default)"
            )
        k.set_defaults(func=main_experiment)


def _methods(text: str) -> list[str]:
    if text == "all":
        return list(ALL)
    methods = [m.strip() for m in text.split(",") if m.strip()]
    bad = [m for m in methods if m not in ALL]
    if bad or not methods:
        raise SystemExit(f"graspd: unknown method(s) {bad or text!r}; choose from {ALL}")
    return methods


def main_experiment(args: argparse.Namespace) -> int:
    from server.daemon.config import ConfigError, load_dataclass
    from server.experiments.report import plot_curves, summarise, table, write_json
    from server.experiments.runner import Job, run_jobs
    from server.experiments.scenario import Scenario, trials
    from server.experiments.trial import DISTURBANCES

    if args.trials_per_range < 1 or args.workers < 1:
        print("graspd: --trials-per-range and --workers must be at least 1", file=sys.stderr)
        return 2
    try:
        scenario = load_dataclass(Scenario, args.scenario) if args.scenario else Scenario()
    except ConfigError as e:
        print(f"graspd: {e}", file=sys.stderr)
        return 2
    methods = _methods(args.method)
    kinds: list[str | None] = [None]
    if args.experiment == "disturbance":
        kinds = list(DISTURBANCES) if args.kinds == "all" else args.kinds.split(",")
        bad = [k for k in kinds if k not in DISTURBANCES]
        if bad:
            print(
                f"graspd: unknown disturbance(s) {bad}; choose from {DISTURBANCES}", file=sys.stderr
            )
            return 2
    specs = trials(scenario, args.trials_per_range, args.seed)
    jobs = [Job(s, m, k, scenario.protocol) for k in kinds for s in specs for m in methods]
    done = 0
    t0 = time.monotonic()

    def progress(_: object) -> None:
        nonlocal done
        done += 1
        if done % 50 == 0 or done == len(jobs):
            rate = done / max(time.monotonic() - t0, 1e-9)
            print(f"{done}/{len(jobs)} trials, {rate:.1f}/s", file=sys.stderr, flush=True)

    results = run_jobs(jobs, args.workers, progress)
    wall = time.monotonic() - t0
    summary = summarise(results)
    title = "Table 1" if args.experiment == "table1" else "Disturbance runs"
    print(table(summary, f"{title} on the simulated rig (seed {args.seed})"))
    print(f"{len(results)} trials in {wall:.0f} s with {args.workers} worker(s)")
    if args.json:
        meta = {
            "experiment": args.experiment,
            "trials_per_range": args.trials_per_range,
            "seed": args.seed,
            "methods": methods,
            "workers": args.workers,
            "wall_s": wall,
            "scenario": args.scenario,
        }
        write_json(Path(args.json), summary, results, meta)
    if args.plot:
        for path in plot_curves(results, Path(args.plot)):
            print(f"wrote {path}")
    return 0
