"""What every experiment command checks of its arguments, said once."""

from __future__ import annotations

import sys

from server.experiments.scenario import MAX_PER_RANGE, MAX_SEED, Scenario, load_scenario
from server.tables import ConfigError


def run_size_ok(trials_per_range: int, workers: int, seed: int) -> bool:
    """Whether a run's size and seed are possible; False after saying why on stderr."""
    if not 1 <= trials_per_range <= MAX_PER_RANGE or workers < 1:
        print(
            f"graspd: --trials-per-range must be in 1..{MAX_PER_RANGE}, --workers at least 1",
            file=sys.stderr,
        )
        return False
    if not 0 <= seed <= MAX_SEED:
        print(f"graspd: --seed must be in 0..{MAX_SEED}", file=sys.stderr)
        return False
    return True


def scenario_arg(path: str | None) -> Scenario | None:
    """``--scenario FILE`` (none: the paper's protocol); None after saying why not."""
    try:
        return load_scenario(path) if path else Scenario()
    except ConfigError as e:
        print(f"graspd: {e}", file=sys.stderr)
        return None
