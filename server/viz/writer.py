"""Applies node tables to a viser scene, resending only the nodes that changed.

Used from one worker thread at a time (the service's): viser's scene calls serialise and
queue messages, work that stays off the daemon's event loop.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from typing import Any

from server.viz.nodes import Node

log = logging.getLogger("graspd.viz")


class SceneWriter:
    def __init__(self, scene: Any) -> None:
        """``scene``: a ``viser.SceneApi`` (the server's ``scene``)."""
        self._scene = scene
        self._handles: dict[str, Any] = {}
        self._applied: dict[str, Node] = {}
        self.applied: Mapping[str, Node] = {}
        """The nodes as last drawn, by name: a fresh copy after each ``apply``, so that the
        loop thread can read it while the worker applies the next one."""

    def apply(self, nodes: Mapping[str, Node]) -> None:
        for name in [n for n in self._applied if n not in nodes]:
            handle = self._handles.pop(name)
            del self._applied[name]
            handle.remove()
        for name, node in nodes.items():
            if self._applied.get(name) == node:
                continue
            # Same-name replacement is viser's way to change a node's geometry.
            self._handles[name] = node.add(self._scene, name)
            self._applied[name] = node
        self.applied = dict(self._applied)
