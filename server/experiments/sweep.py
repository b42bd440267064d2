"""A sweep's JSON written as its trials finish, and a sweep resumed from it.

Each trial in the file is keyed by its seed, method, disturbance, scenario (a digest of
the ranges and protocol it was drawn under) and gain K: a resumed sweep takes from the file
exactly the trials it would run again with the same key, and runs only the rest. The file
is replaced atomically (written beside, then renamed), so a run killed at any point leaves the last
complete version: ``meta.complete`` is false until every trial is in.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import time
from pathlib import Path
from typing import Any

from server.experiments.runner import Job
from server.experiments.scenario import Scenario
from server.experiments.trial import TrialResult

TrialKey = tuple[int, str, str | None, str, float | None]
"""Seed, method, disturbance, scenario digest, gain K."""

_FIELDS = {f.name for f in dataclasses.fields(TrialResult)}


class SweepFileError(ValueError):
    """A file given to resume from that is not a sweep's JSON."""


def scenario_digest(scenario: Scenario) -> str:
    """Sixteen hex digits that change with any range or protocol setting."""
    text = json.dumps(dataclasses.asdict(scenario), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def job_key(job: Job, scenario: str) -> TrialKey:
    return (job.spec.seed, job.method, job.disturbance, scenario, job.gain)


def trial_record(result: TrialResult, scenario: str) -> dict[str, Any]:
    """A trial as the JSON holds it: its result and the scenario it ran under."""
    return {**result.as_dict(), "scenario": scenario}


def load_partial(path: Path) -> dict[TrialKey, TrialResult]:
    """The finished trials of an earlier run's JSON, by key; nothing if there is no file."""
    try:
        doc = json.loads(path.read_text())
    except FileNotFoundError:
        return {}
    except (OSError, ValueError) as e:
        raise SweepFileError(f"cannot resume from {path}: not readable JSON ({e})") from None
    trials = doc.get("trials") if isinstance(doc, dict) else None
    if not isinstance(trials, list):
        raise SweepFileError(f"cannot resume from {path}: no 'trials' list (not a sweep's JSON)")
    done: dict[TrialKey, TrialResult] = {}
    for n, t in enumerate(trials):
        try:
            result = TrialResult(**{k: v for k, v in t.items() if k in _FIELDS})
            gain = None if t.get("gain") is None else float(t["gain"])
            key = (int(t["seed"]), str(t["method"]), t["disturbance"], str(t["scenario"]), gain)
        except (TypeError, KeyError, AttributeError) as e:
            why = f"cannot resume from {path}: trial {n} is malformed ({e!r})"
            raise SweepFileError(why) from None
        result.delta_range = (float(result.delta_range[0]), float(result.delta_range[1]))
        done[key] = result
    return done


class SweepFile:
    """The JSON of a running sweep: ``add`` each trial as it finishes, ``finish`` at the end."""

    def __init__(
        self, path: Path, meta: dict[str, Any], scenario: str, total: int, every_s: float = 1.0
    ) -> None:
        self.path = path
        self.meta = meta
        self.scenario = scenario
        self.total = total
        self.every_s = every_s
        """Rewrites of the partial file are at least this far apart (it grows with the run)."""
        self._done: list[dict[str, Any]] = []
        self._written = 0.0

    def add(self, result: TrialResult) -> None:
        self._done.append(trial_record(result, self.scenario))
        if time.monotonic() - self._written >= self.every_s:
            self._write({"rows": []}, self._done, complete=False)

    def flush(self) -> None:
        """Write every trial added so far (a sweep stopping short)."""
        self._write({"rows": []}, self._done, complete=False)

    def finish(self, summary: dict[str, Any], results: list[TrialResult]) -> None:
        """The whole sweep: summary rows and every trial in the jobs' order."""
        self._write(summary, [trial_record(r, self.scenario) for r in results], complete=True)

    def _write(self, summary: dict[str, Any], trials: list[dict[str, Any]], complete: bool) -> None:
        from server.experiments.report import machine

        meta = {
            **self.meta,
            "scenario_digest": self.scenario,
            "complete": complete,
            "done": len(trials),
            "total": self.total,
            "machine": machine(),
        }
        doc = {"meta": meta, **summary, "trials": trials}
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(doc, indent=1))
        os.replace(tmp, self.path)
        self._written = time.monotonic()
