"""Timers, order statistics and the machine a run was measured on."""

from __future__ import annotations

import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from importlib import metadata
from typing import Any

import numpy as np


def summary(samples_s: Sequence[float], unit: str = "ms") -> dict[str, Any]:
    """Median, p90, p99, mean and min of timings given in seconds, in ``unit`` (ms or us)."""
    k = {"ms": 1e3, "us": 1e6, "s": 1.0}[unit]
    a = np.asarray(samples_s, float) * k
    return {
        f"median_{unit}": float(np.median(a)),
        f"p90_{unit}": float(np.percentile(a, 90)),
        f"p99_{unit}": float(np.percentile(a, 99)),
        f"mean_{unit}": float(np.mean(a)),
        f"min_{unit}": float(np.min(a)),
        "samples": len(a),
    }


def time_calls(fn: Callable[[], object], n: int) -> list[float]:
    """Wall seconds of ``n`` calls of ``fn``, one sample per call."""
    out = []
    clock = time.perf_counter_ns
    for _ in range(n):
        t0 = clock()
        fn()
        out.append((clock() - t0) * 1e-9)
    return out


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() in ("model name", "Model", "Hardware", "cpu model"):
                    return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def load() -> list[float]:
    """The 1, 5 and 15 minute load averages."""
    return [round(x, 2) for x in os.getloadavg()]


def machine() -> dict[str, Any]:
    import cv2

    try:
        skimage_version: str | None = metadata.version("scikit-image")
    except metadata.PackageNotFoundError:
        skimage_version = None
    return {
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "machine": platform.machine(),
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "opencv_threads": cv2.getNumThreads(),
        "scikit_image": skimage_version,
        "openblas_coretype": os.environ.get("OPENBLAS_CORETYPE"),
        "load_average": load(),
    }


def _proc_stat() -> tuple[float, float] | None:
    """Busy and total CPU seconds of the whole machine since boot (Linux), or None."""
    try:
        with open("/proc/stat", encoding="ascii") as f:
            fields = [float(v) for v in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    hz = float(os.sysconf("SC_CLK_TCK"))
    total = sum(fields[:8])  # user nice system idle iowait irq softirq steal
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0.0)
    return (total - idle) / hz, total / hz


def _own_cpu() -> float:
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


class CpuMeter:
    """How busy the machine was over a span, and how much of it was not us.

    The load average lags by a minute; this counts CPU time itself: the whole machine's busy
    time (``/proc/stat``) and this process's own (with its waited-for workers), both in
    cores (busy seconds per wall second).
    """

    def __init__(self) -> None:
        self.t0 = time.monotonic()
        self.load0 = load()
        self.stat0 = _proc_stat()
        self.own0 = _own_cpu()

    def stop(self) -> dict[str, Any]:
        wall = max(time.monotonic() - self.t0, 1e-9)
        own = (_own_cpu() - self.own0) / wall
        out: dict[str, Any] = {
            "wall_s": wall,
            "load_average_start": self.load0,
            "own_cores": own,
            "busy_cores": None,
            "others_cores": None,
        }
        stat1 = _proc_stat()
        if self.stat0 is not None and stat1 is not None:
            busy = (stat1[0] - self.stat0[0]) / wall
            out["busy_cores"] = busy
            out["others_cores"] = max(0.0, busy - own)
        return out
