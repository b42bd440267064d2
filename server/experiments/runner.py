"""Running many trials: in this process, over local worker processes, or on a Dask cluster.

Every way yields ``(index, result)`` pairs as trials finish (``index`` into the jobs), so
that progress and the partial JSON follow the run; ``run_jobs`` gathers them in the jobs'
order. A trial is a function of its job alone (the renderer's noise included, see
``Renderer._noise_offset``), so where it ran does not change its result.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import signal
import threading
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

from server.experiments.scenario import ProtocolConfig, TrialSpec
from server.experiments.trial import TrialResult, run_trial


@dataclass(frozen=True)
class Job:
    spec: TrialSpec
    """The trial's unknowns (its seed draws them)."""
    method: str
    """The estimator under test."""
    disturbance: str | None
    """What disturbs the rig in the middle of the approach; None: nothing."""
    protocol: ProtocolConfig
    """D_x, tolerance, repetitions."""
    gain: float
    """K of eq 8 on every axis, for this method (a gains file's, or forced)."""
    gain_from: str = "forced"
    """Where ``gain`` came from: a gains file's path, or "forced"."""


def _quiet() -> None:
    # Faults provoked by a bad estimate are results here, not news.
    logging.getLogger("graspd").setLevel(logging.CRITICAL)
    os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")


def run_job(job: Job) -> TrialResult:
    """One job, start to end, in a fresh event loop: what a worker process or a Dask
    worker runs."""
    _quiet()
    return asyncio.run(
        run_trial(
            job.spec,
            job.method,
            job.protocol,
            job.disturbance,
            gain=job.gain,
            gain_from=job.gain_from,
        )
    )


def _run_chunk(jobs: list[Job]) -> list[TrialResult]:
    return [run_job(job) for job in jobs]


def iter_local(
    jobs: list[Job], workers: int = 1, chunk: int = 10
) -> Iterator[tuple[int, TrialResult]]:
    """``(index, result)`` as trials finish, here (``workers`` 1) or in worker processes.

    Ctrl-C stops the run between trials (KeyboardInterrupt once the trials under way are
    done; a second Ctrl-C at once): a trial cut short is no result, and asyncio's own
    handling of it can let a trial finish as if nothing happened.
    """
    with _stop_between_trials() as stopping:
        if workers <= 1:
            for i, job in enumerate(jobs):
                yield i, run_job(job)
                if stopping():
                    raise KeyboardInterrupt
            return
        # Small chunks keep the workers busy to the end and let progress be reported.
        pool = ProcessPoolExecutor(max_workers=workers, initializer=_ignore_sigint)
        try:
            futures = {
                pool.submit(_run_chunk, jobs[i : i + chunk]): i for i in range(0, len(jobs), chunk)
            }
            skipped = False
            for fut in as_completed(futures):
                if stopping():
                    for other in futures:
                        other.cancel()  # those not started; the running ones are kept
                if fut.cancelled():
                    skipped = True
                    continue
                start = futures[fut]
                for k, r in enumerate(fut.result()):
                    yield start + k, r
            if skipped:
                raise KeyboardInterrupt
        finally:
            pool.shutdown(wait=False, cancel_futures=True)


def _ignore_sigint() -> None:
    # Ctrl-C reaches the whole process group: the parent decides when the run stops.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def _stop_between_trials() -> Iterator[Callable[[], bool]]:
    """While it is open, a first SIGINT is only noted (the callable tells whether one came)."""
    if threading.current_thread() is not threading.main_thread():
        yield lambda: False  # signals reach the main thread only
        return
    asked = False

    def note(signum: int, frame: Any) -> None:
        nonlocal asked
        if asked:
            raise KeyboardInterrupt
        asked = True

    previous = signal.signal(signal.SIGINT, note)
    try:
        yield lambda: asked
    finally:
        signal.signal(signal.SIGINT, previous)


def run_jobs(
    jobs: Iterable[Job],
    workers: int = 1,
    progress: Callable[[TrialResult], None] | None = None,
    chunk: int = 10,
) -> list[TrialResult]:
    """Every job's result, in the jobs' order."""
    jobs = list(jobs)
    results: list[TrialResult | None] = [None] * len(jobs)
    for i, r in iter_local(jobs, workers, chunk):
        results[i] = r
        if progress is not None:
            progress(r)
    return [r for r in results if r is not None]
