"""``graspd experiment session``: several grasps per daemon, warm and cold (session.py)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any


def add_session_parser(kinds: Any, parents: list[Any]) -> None:
    text = "several grasps per session on one daemon: repetitions by grasp number"
    k = kinds.add_parser("session", parents=parents, help=text, description=text)
    k.add_argument("--sessions-per-range", type=int, default=10, metavar="N")
    k.add_argument("--grasps", type=int, default=5, metavar="G")
    k.add_argument("--seed", type=int, default=1)
    k.add_argument(
        "--method", default="lsq,adaptive", help="comma-separated (default lsq,adaptive)"
    )
    k.add_argument("--cold", action="store_true", help="also adaptive forgetting before each grasp")
    k.add_argument("--scenario", metavar="FILE", help="TOML overriding ranges and protocol")
    k.add_argument("--gain", type=float, metavar="K", help="one gain for every method")
    k.add_argument("--gains", metavar="FILE", help="each method's gain (default: the project's)")
    k.add_argument("--workers", type=int, default=1, metavar="K")
    k.add_argument("--json", metavar="PATH", help="write every grasp here")
    k.set_defaults(func=main_session)


def main_session(args: argparse.Namespace) -> int:
    from server.experiments.args import scenario_arg
    from server.experiments.gains_cli import resolve_gains
    from server.experiments.scenario import trials
    from server.experiments.session import run_session_job, summary

    if args.sessions_per_range < 1 or args.grasps < 1 or args.workers < 1:
        print("graspd: --sessions-per-range, --grasps and --workers must be >= 1", file=sys.stderr)
        return 2
    methods = [m.strip() for m in args.method.split(",") if m.strip()]
    if not methods or any(m not in ("paper", "lsq", "adaptive", "broyden") for m in methods):
        print(f"graspd: unknown method(s) in {args.method!r}", file=sys.stderr)
        return 2
    scenario = scenario_arg(args.scenario)
    if scenario is None:
        return 2
    try:  # each method at its tuned gain (the project's gains file), or --gain on all
        gains = resolve_gains(methods, scenario, args.gains, args.gain)
    except ValueError as e:
        print(f"graspd: {e}", file=sys.stderr)
        return 2
    variants = [(m, True) for m in methods]
    if args.cold and "adaptive" in methods:
        variants.append(("adaptive", False))
    specs = trials(scenario, args.sessions_per_range, args.seed)
    jobs = [
        (s, m, scenario.protocol, gains[m][0], args.grasps, w) for s in specs for m, w in variants
    ]
    t0 = time.monotonic()
    results = []
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for k, rs in enumerate(pool.map(run_session_job, jobs), 1):
            results += rs
            print(f"{k}/{len(jobs)} sessions", file=sys.stderr, flush=True)
    print(summary(results))
    print(f"{len(jobs)} sessions in {time.monotonic() - t0:.0f} s with {args.workers} worker(s)")
    if args.json:
        doc = {"meta": {"sessions_per_range": args.sessions_per_range, "grasps": args.grasps,
                        "seed": args.seed, "scenario": args.scenario,
                        "gains": {m: g for m, (g, _) in gains.items()}},
               "grasps": [r.as_dict() for r in results]}  # fmt: skip
        Path(args.json).write_text(json.dumps(doc, indent=1))
    return 0
