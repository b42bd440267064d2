"""``graspd experiment table1 | disturbance | gains | session``."""

from __future__ import annotations

import argparse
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
        help="reproduce the paper's Table 1 on the simulated rig; disturbance runs; gains",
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
        k.add_argument(
            "--scenario", metavar="FILE", help="a scenario (scenarios/*.toml; default: paper)"
        )
        k.add_argument(
            "--gain",
            type=float,
            metavar="K",
            help="one proportional gain (eq 8's K_x = K_y = K_z) forced on every method",
        )
        k.add_argument(
            "--gains",
            metavar="FILE",
            help="each method's tuned gain, from `graspd experiment gains --out FILE`"
            " (default: scenarios/gains.toml, the project's measured one)",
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
    from server.experiments.gains_cli import add_gains_parser

    add_gains_parser(kinds, parents)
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
    from server.experiments.args import run_size_ok, scenario_arg
    from server.experiments.cluster import check_address
    from server.experiments.trial import DISTURBANCES

    if not run_size_ok(args.trials_per_range, args.workers, args.seed):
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
    scenario = scenario_arg(args.scenario)
    if scenario is None:
        return 2
    methods = _methods(args.method)
    if args.baseline not in ALL:
        print(f"graspd: unknown --baseline {args.baseline!r}; choose from {ALL}", file=sys.stderr)
        return 2
    from server.experiments.gains_cli import resolve_gains

    try:
        gains = resolve_gains(methods, scenario, args.gains, args.gain)
    except ValueError as e:
        print(f"graspd: {e}", file=sys.stderr)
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
    return _sweep(args, scenario, methods, kinds, gains)


def _sweep(
    args: argparse.Namespace,
    scenario: Any,
    methods: list[str],
    kinds: list[str | None],
    gains: dict[str, tuple[float, str]],
) -> int:
    from dataclasses import asdict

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
    jobs = [
        Job(s, m, k, scenario.protocol, *gains[m]) for k in kinds for s in specs for m in methods
    ]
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
        "gains": {m: {"gain": k, "from": src} for m, (k, src) in gains.items()},
        # The scenario by name and as it ran (every key, the defaults included).
        "scenario_name": Path(args.scenario).stem if args.scenario else "default",
        "scenario_content": asdict(scenario),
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
