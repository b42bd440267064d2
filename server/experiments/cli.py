"""``graspd experiment table1 | disturbance | session``."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

from server.experiments.session_cli import add_session_parser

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
        k.add_argument(
            "--gain",
            type=float,
            metavar="K",
            help="one proportional gain (eq 8's K_x = K_y = K_z) for every method",
        )
        k.add_argument(
            "--baseline",
            default="paper",
            metavar="METHOD",
            help="the method the paired tests compare every other with (default paper)",
        )
        k.add_argument("--json", metavar="PATH", help="write summary and every trial here")
        k.add_argument("--plot", metavar="DIR", help="write approach curves (PNG) here")
        k.add_argument("--workers", type=int, default=1, metavar="K", help="local worker processes")
        k.add_argument(
            "--scheduler",
            metavar="tcp://HOST:PORT",
            help="run the trials on this Dask cluster's workers instead",
        )
        k.add_argument(
            "--resume",
            action="store_true",
            help="with --json: keep the trials the file already holds, run only the rest",
        )
        if name == "disturbance":
            k.add_argument(
                "--kinds", default="all", help="comma-separated disturbances, or all (default)"
            )
        k.set_defaults(func=main_experiment)
    add_session_parser(kinds, parents)


def _methods(text: str) -> list[str]:
    if text == "all":
        return list(ALL)
    methods = [m.strip() for m in text.split(",") if m.strip()]
    bad = [m for m in methods if m not in ALL]
    if bad or not methods:
        raise SystemExit(f"graspd: unknown method(s) {bad or text!r}; choose from {ALL}")
    return methods


def main_experiment(args: argparse.Namespace) -> int:
    from server.experiments.cluster import check_address
    from server.experiments.scenario import Scenario, load_scenario
    from server.experiments.trial import DISTURBANCES
    from server.tables import ConfigError

    if args.trials_per_range < 1 or args.workers < 1:
        print("graspd: --trials-per-range and --workers must be at least 1", file=sys.stderr)
        return 2
    if args.scheduler is not None:
        if args.workers != 1:
            print(
                "graspd: --workers is for local runs; a cluster has its own (give one of"
                " --workers and --scheduler)",
                file=sys.stderr,
            )
            return 2
        try:
            check_address(args.scheduler)
        except ValueError as e:
            print(f"graspd: {e}", file=sys.stderr)
            return 2
    if args.resume and not args.json:
        print("graspd: --resume needs --json PATH (the sweep's partial JSON)", file=sys.stderr)
        return 2
    try:
        scenario = load_scenario(args.scenario) if args.scenario else Scenario()
    except ConfigError as e:
        print(f"graspd: {e}", file=sys.stderr)
        return 2
    if args.gain is not None:
        if not 0 < args.gain <= 1.5:
            print("graspd: --gain must be in (0, 1.5]", file=sys.stderr)
            return 2
        k = (args.gain,) * 3
        scenario = dataclasses.replace(
            scenario, protocol=dataclasses.replace(scenario.protocol, gains=k, gains_ours=k)
        )
    methods = _methods(args.method)
    if args.baseline not in ALL:
        print(f"graspd: unknown --baseline {args.baseline!r}; choose from {ALL}", file=sys.stderr)
        return 2
    kinds: list[str | None] = [None]
    if args.experiment == "disturbance":
        kinds = list(DISTURBANCES) if args.kinds == "all" else args.kinds.split(",")
        bad = [k for k in kinds if k not in DISTURBANCES]
        if bad:
            print(
                f"graspd: unknown disturbance(s) {bad}; choose from {DISTURBANCES}", file=sys.stderr
            )
            return 2
    return _sweep(args, scenario, methods, kinds)


def _sweep(
    args: argparse.Namespace, scenario: Any, methods: list[str], kinds: list[str | None]
) -> int:
    from server.experiments.cluster import ClusterError, iter_dask
    from server.experiments.report import intervals_table, plot_curves, summarise, table
    from server.experiments.runner import Job, iter_local
    from server.experiments.scenario import trials
    from server.experiments.sweep import (
        SweepFile,
        SweepFileError,
        job_key,
        load_partial,
        scenario_digest,
    )
    from server.experiments.trial import TrialResult

    specs = trials(scenario, args.trials_per_range, args.seed)
    jobs = [Job(s, m, k, scenario.protocol) for k in kinds for s in specs for m in methods]
    digest = scenario_digest(scenario)
    results: list[TrialResult | None] = [None] * len(jobs)
    if args.resume:
        try:
            earlier = load_partial(Path(args.json))
        except SweepFileError as e:
            print(f"graspd: {e}", file=sys.stderr)
            return 2
        for i, job in enumerate(jobs):
            results[i] = earlier.get(job_key(job, digest))
        kept = sum(r is not None for r in results)
        print(f"resuming: {kept} of {len(jobs)} trials from {args.json}", file=sys.stderr)
    meta = {
        "experiment": args.experiment,
        "trials_per_range": args.trials_per_range,
        "seed": args.seed,
        "methods": methods,
        "workers": args.workers,
        "scheduler": args.scheduler,
        "scenario": args.scenario,
    }
    out = SweepFile(Path(args.json), meta, digest, len(jobs)) if args.json else None
    for r in results:
        if r is not None and out is not None:
            out.add(r)
    todo = [i for i, r in enumerate(results) if r is None]
    todo_jobs = [jobs[i] for i in todo]
    done, t0 = len(jobs) - len(todo), time.monotonic()
    last_report = t0
    try:
        stream = (
            iter_dask(todo_jobs, args.scheduler)
            if args.scheduler
            else iter_local(todo_jobs, args.workers, chunk=1)  # Ctrl-C: stops within a trial
        )
        for k, r in stream:
            results[todo[k]] = r
            done += 1
            if out is not None:
                out.add(r)
            now = time.monotonic()
            if done == len(jobs) or done % 50 == 0 or now - last_report >= 5.0:
                last_report = now
                rate = (done - len(jobs) + len(todo)) / max(now - t0, 1e-9)
                print(f"{done}/{len(jobs)} trials, {rate:.1f}/s", file=sys.stderr, flush=True)
    except (ClusterError, KeyboardInterrupt) as e:
        if out is not None:
            out.flush()
        hint = " (--resume carries on from --json)" if out is not None else ""
        why = "interrupted" if isinstance(e, KeyboardInterrupt) else str(e)
        print(f"graspd: {why}: {done} of {len(jobs)} trials done{hint}", file=sys.stderr)
        return 130 if isinstance(e, KeyboardInterrupt) else 1
    wall = time.monotonic() - t0
    finished = [r for r in results if r is not None]
    summary = summarise(finished, args.baseline)
    title = "Table 1" if args.experiment == "table1" else "Disturbance runs"
    print(table(summary, f"{title} on the simulated rig (seed {args.seed})"))
    print()
    print(intervals_table(summary))
    where = f"on {args.scheduler}" if args.scheduler else f"with {args.workers} worker(s)"
    print(f"{len(todo)} trials in {wall:.0f} s {where}")
    if out is not None:
        out.meta["wall_s"] = wall
        out.finish(summary, finished)
    if args.plot:
        for path in plot_curves(finished, Path(args.plot)):
            print(f"wrote {path}")
    return 0
