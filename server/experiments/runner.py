"""Running many trials: in this process, or spread over worker processes."""

from __future__ import annotations

import asyncio
import logging
import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

from server.experiments.scenario import ProtocolConfig, TrialSpec
from server.experiments.trial import TrialResult, run_trial


@dataclass(frozen=True)
class Job:
    spec: TrialSpec
    method: str
    disturbance: str | None
    protocol: ProtocolConfig


def _quiet() -> None:
    # Faults provoked by a bad estimate are results here, not news.
    logging.getLogger("graspd").setLevel(logging.CRITICAL)
    os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")


async def _run_all(jobs: list[Job], progress: Callable[[TrialResult], None] | None):
    out = []
    for job in jobs:
        r = await run_trial(job.spec, job.method, job.protocol, job.disturbance)
        out.append(r)
        if progress is not None:
            progress(r)
    return out


def _run_chunk(jobs: list[Job]) -> list[TrialResult]:
    _quiet()
    return asyncio.run(_run_all(jobs, None))


def run_jobs(
    jobs: Iterable[Job],
    workers: int = 1,
    progress: Callable[[TrialResult], None] | None = None,
    chunk: int = 10,
) -> list[TrialResult]:
    """Every job's result, in the jobs' order."""
    jobs = list(jobs)
    if workers <= 1:
        _quiet()
        return asyncio.run(_run_all(jobs, progress))
    # Small chunks keep the workers busy to the end and let progress be reported.
    starts = list(range(0, len(jobs), chunk))
    results: list[TrialResult | None] = [None] * len(jobs)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(_run_chunk, jobs[i : i + chunk]): i for i in starts}
        for fut in as_completed(futures):
            i = futures[fut]
            for k, r in enumerate(fut.result()):
                results[i + k] = r
                if progress is not None:
                    progress(r)
    return [r for r in results if r is not None]
