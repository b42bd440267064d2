"""Running many trials: in this process, over local worker processes, or on a Dask cluster.

Every way yields ``(index, result)`` pairs as trials finish (``index`` into the jobs), so
that progress and the partial JSON follow the run; ``run_jobs`` gathers them in the jobs'
order. A trial is a function of its job alone (the renderer's noise included, see
``Renderer._noise_offset``), so where it ran does not change its result.
"""

from __future__ import annotations

import asyncio
import logging
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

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
    """Gains, tolerance, repetitions."""


def _quiet() -> None:
    # Faults provoked by a bad estimate are results here, not news.
    logging.getLogger("graspd").setLevel(logging.CRITICAL)
    os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")


def run_job(job: Job) -> TrialResult:
    """One job, start to end, in a fresh event loop: what a worker process or a Dask
    worker runs."""
    _quiet()
    return asyncio.run(run_trial(job.spec, job.method, job.protocol, job.disturbance))


def _run_chunk(jobs: list[Job]) -> list[TrialResult]:
    return [run_job(job) for job in jobs]


def iter_local(
    jobs: list[Job], workers: int = 1, chunk: int = 10
) -> Iterator[tuple[int, TrialResult]]:
    """``(index, result)`` as trials finish, here (``workers`` 1) or in worker processes."""
    if workers <= 1:
        for i, job in enumerate(jobs):
            yield i, run_job(job)
        return
    # Small chunks keep the workers busy to the end and let progress be reported.
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {
            pool.submit(_run_chunk, jobs[i : i + chunk]): i for i in range(0, len(jobs), chunk)
        }
        for fut in as_completed(futures):
            start = futures[fut]
            for k, r in enumerate(fut.result()):
                yield start + k, r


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
