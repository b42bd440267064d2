"""The ports file: what ``[rig] ports_file`` in the daemon's config reads.

Keys ``ptu_left ptu_right stand arm`` (pty paths), ``camera_left camera_right`` (stream
URLs) and ``control`` (the base URL of the control API). Written atomically once everything
listens and removed at exit, so that its presence means "sim running".
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

DEFAULT_PATH = "/tmp/graspd-sim/ports.json"


def write_ports_file(path: Path, ports: Mapping[str, str]) -> None:
    """Write atomically: a reader never sees half a file (temp file + rename, same folder)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(dict(ports), f, indent=2)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def remove_ports_file(path: Path, ports: Mapping[str, str]) -> None:
    # Only if it is still ours: a newer sim may have written its own meanwhile.
    try:
        if json.loads(path.read_text()) == dict(ports):
            path.unlink()
    except (OSError, ValueError):
        pass
