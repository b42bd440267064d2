"""``graspd bench [--json PATH] [--quick]``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

Subparsers = argparse._SubParsersAction  # argparse has no public name for it


def _ints(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, not {text!r}"
        ) from None
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected integers of at least 1, not {text!r}")
    return values


def add_bench_parser(sub: Subparsers[argparse.ArgumentParser], parents: list[Any]) -> None:
    text = (
        "measure the vision pipeline against OpenCV, scikit-image and a floor, the estimate "
        "and control step, grasps end to end, and growth with image size and workers"
    )
    p = sub.add_parser("bench", parents=parents, help=text, description=text)
    p.add_argument("--json", metavar="PATH", help="write every figure here")
    p.add_argument(
        "--quick",
        action="store_true",
        help="few pairs and repetitions, no real-speed grasps, small experiments (seconds)",
    )
    p.add_argument("--repeat", type=int, metavar="N", help="override every repetition count")
    p.add_argument("--scenes", type=int, metavar="N", help="stereo pairs to compare on")
    p.add_argument(
        "--grasps", type=int, metavar="N", help="grasps at device time 0 (default 5, quick 1)"
    )
    p.add_argument(
        "--real-grasps",
        type=int,
        metavar="N",
        help="grasps at real speed, tens of seconds each (default 2, quick 0)",
    )
    p.add_argument(
        "--lift-sessions",
        type=int,
        metavar="N",
        help="sessions timed from grasp request to lift at real speed, a cold and a warm "
        "grasp each (default 5, quick 0)",
    )
    p.add_argument("--trials", type=_ints, metavar="N,M", help="experiment sizes (default 6,12)")
    p.add_argument("--workers", type=_ints, metavar="K,L", help="worker counts (default 1,2)")
    p.add_argument("--seed", type=int, help="scenario seed of the scenes and trials (default 1)")
    p.set_defaults(func=main_bench)


def main_bench(args: argparse.Namespace) -> int:
    from server.bench.report import table, write_json
    from server.bench.run import BenchOptions, run

    for name in ("repeat", "scenes", "grasps", "real_grasps", "lift_sessions"):
        v = getattr(args, name)
        if v is not None and v < (0 if name in ("real_grasps", "lift_sessions") else 1):
            print(f"graspd: --{name.replace('_', '-')} is too small: {v}", file=sys.stderr)
            return 2
    try:
        import skimage  # noqa: F401
    except ImportError:
        print("graspd: the bench needs scikit-image (pip install scikit-image)", file=sys.stderr)
        return 2
    opts = BenchOptions.make(
        args.quick,
        args.repeat,
        scenes=args.scenes,
        grasps_fast=args.grasps,
        grasps_real=args.real_grasps,
        lift_sessions=args.lift_sessions,
        trials=args.trials,
        workers=args.workers,
        seed=args.seed,
    )

    def progress(text: str) -> None:
        print(f"bench: {text}", file=sys.stderr, flush=True)

    result = run(opts, progress)
    print(table(result))
    if args.json:
        write_json(Path(args.json), result)
        print(f"wrote {args.json}")
    return 0
