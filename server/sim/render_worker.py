"""The embedded rig's camera frames, rendered in a process of their own.

Rendering is mostly small numpy calls that hold the GIL: in the daemon's process, 50 frames a
second of it delay the event loop by up to a switch interval at a time (p99 of a 10 ms
ticker about 5 ms, against under 1 ms without it). A real rig's frames come from a frame
grabber, not from the daemon's CPU, so the embedded rig renders where a real camera would:
outside. The worker (``python -m server.sim.render_worker``: a plain subprocess, so that
nothing depends on how the daemon's own ``__main__`` was started) holds a ``Renderer`` per
camera built with the rig's seeds; it is sent the camera and the solids for each frame and
sends back raw bytes.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Mapping
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from server.sim.camera_model import Camera
from server.sim.render import ImagingParams, Renderer
from server.sim.scene import Solid

log = logging.getLogger("graspd.sim.render")

READY = b"ready"
FRAME_TIMEOUT_S = 10.0
"""A worker that gives no frame within this is taken for dead."""


class RenderWorkerError(RuntimeError):
    """The worker died or stopped answering; the rig renders in-process from then on."""


class RenderWorker:
    """A rendering subprocess. ``render`` is safe to call from several threads; until the
    worker has started (numpy and OpenCV imported) it returns None and the caller renders
    the frame itself, so that a rig's first frames never wait for it."""

    def __init__(
        self,
        width: int,
        height: int,
        imaging: ImagingParams,
        seeds: Mapping[str, int | np.random.SeedSequence],
    ) -> None:
        self.shape = (height, width)
        self._proc = subprocess.Popen(
            # -P: not the working directory's `server` (any folder of that name would do),
            # but the one this process runs, from a wheel, a source tree or an editable install.
            [sys.executable, "-P", "-m", __name__],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            close_fds=True,
            env=_worker_env(),
        )
        assert self._proc.stdin is not None and self._proc.stdout is not None
        self._tx = Connection(os.dup(self._proc.stdin.fileno()), readable=False)
        self._rx = Connection(os.dup(self._proc.stdout.fileno()), writable=False)
        self._proc.stdin.close()
        self._proc.stdout.close()
        self._lock = threading.Lock()
        self._ready = False
        self._closed = False
        self._tx.send((width, height, imaging, seeds))

    def wait_ready(self, timeout: float) -> bool:
        """Block until the worker has started (True) or ``timeout`` passes (False)."""
        with self._lock:
            if not self._ready and not self._closed and self._rx.poll(timeout):
                self._ready = self._rx.recv_bytes() == READY
            return self._ready

    def render(self, side: str, cam: Camera, solids: list[Solid]) -> np.ndarray | None:
        with self._lock:
            if self._closed:
                raise RenderWorkerError("the render worker is closed")
            try:
                if not self._ready:
                    if not self._rx.poll(0):
                        return None  # still starting
                    if self._rx.recv_bytes() != READY:
                        raise RenderWorkerError("the render worker did not start")
                    self._ready = True
                self._tx.send((side, cam, solids))
                if not self._rx.poll(FRAME_TIMEOUT_S):
                    raise RenderWorkerError(f"no frame from the worker in {FRAME_TIMEOUT_S:g} s")
                data = self._rx.recv_bytes()
            except (EOFError, OSError) as e:
                raise RenderWorkerError(f"the render worker went away: {e!r}") from e
        return np.frombuffer(data, np.uint8).reshape(self.shape)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._tx.close()  # the worker reads EOF and exits
            self._rx.close()
        try:
            self._proc.wait(2.0)
        except subprocess.TimeoutExpired:
            log.warning("event=render_worker_kill pid=%s", self._proc.pid)
            self._proc.kill()
            self._proc.wait(1.0)

    @property
    def alive(self) -> bool:
        return self._proc.poll() is None

    def __del__(self) -> None:  # a rig dropped without close() must not leave a process
        proc: Any = getattr(self, "_proc", None)
        if proc is not None and proc.poll() is None:
            proc.kill()


def _worker_env() -> dict[str, str]:
    """This environment with the folder that holds our ``server`` package first on the path."""
    import server

    root = os.path.dirname(os.path.dirname(os.path.abspath(server.__file__)))
    path = os.environ.get("PYTHONPATH")
    return {**os.environ, "PYTHONPATH": root if not path else os.pathsep.join((root, path))}


def _serve(rx: Connection, tx: Connection) -> None:
    try:
        width, height, imaging, seeds = rx.recv()
        renderers = {side: Renderer(width, height, imaging, seed=s) for side, s in seeds.items()}
        tx.send_bytes(READY)
        while True:
            side, cam, solids = rx.recv()
            img, _ = renderers[side].render(cam, solids)
            tx.send_bytes(img.tobytes())
    except (EOFError, OSError):
        return  # the rig closed the pipes, or its process went away


if __name__ == "__main__":
    # Ctrl-C reaches the whole process group: the rig closes the worker, not the signal.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # Frames go out on what was stdout; anything printed goes to stderr instead.
    _rx, _tx = Connection(os.dup(0), writable=False), Connection(os.dup(1), readable=False)
    os.dup2(2, 1)
    _serve(_rx, _tx)
