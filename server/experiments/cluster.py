"""Trials on an existing Dask cluster (``graspd experiment ... --scheduler tcp://HOST:PORT``).

One Dask task per trial, each running ``runner.run_job`` on a worker; results come back as
they finish. The workers need the same graspd installed (they import ``server`` to unpickle
the jobs); one thread per worker process suits trials best, since a trial is Python that
holds the GIL (``dask worker ADDRESS --nthreads 1 --nworkers K``).
"""

from __future__ import annotations

import logging
import uuid
from collections.abc import Iterator

from server.experiments.runner import Job, run_job
from server.experiments.trial import TrialResult

log = logging.getLogger("graspd.experiments")

CONNECT_TIMEOUT_S = 10.0


class ClusterError(RuntimeError):
    """The scheduler cannot be reached, or the cluster has no workers to run trials."""


def check_address(address: str) -> str:
    """A scheduler address as Dask takes it (``tcp://host:port``); raises ValueError."""
    scheme, sep, rest = address.partition("://")
    host, colon, port = rest.rpartition(":")
    if not sep or not scheme or not host or not colon or not port.isdigit():
        raise ValueError(f"--scheduler must look like tcp://HOST:PORT, not {address!r}")
    return address


def iter_dask(jobs: list[Job], address: str) -> Iterator[tuple[int, TrialResult]]:
    """``(index, result)`` as each trial finishes on the cluster at ``address``."""
    from distributed import Client, as_completed

    try:
        client = Client(address, timeout=CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError) as e:
        raise ClusterError(f"cannot reach the Dask scheduler at {address}: {e}") from None
    try:
        try:
            client.wait_for_workers(1, timeout=CONNECT_TIMEOUT_S)
        except TimeoutError:
            raise ClusterError(f"the Dask scheduler at {address} has no workers") from None
        # Keys of this run's own: a resumed or concurrent sweep never shares a task with it.
        run = uuid.uuid4().hex[:8]
        futures = {
            client.submit(run_job, job, key=f"graspd-trial-{run}-{i}", pure=False): i
            for i, job in enumerate(jobs)
        }
        for future in as_completed(futures, loop=client.loop):
            try:
                result = future.result()
            except Exception as e:  # a trial's own errors are results: this is the cluster's
                raise ClusterError(f"the cluster lost a trial: {type(e).__name__}: {e}") from e
            yield futures[future], result
    finally:
        # An interrupted sweep leaves nothing running on the cluster.
        client.close()
