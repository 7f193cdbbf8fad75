"""The null backend: shows nothing, keeps what it was shown (for tests and headless checks)."""

from __future__ import annotations

import threading
import time
from collections import deque

from .backend import Backend, Viewer, readouts
from .frames import Frame


class NullBackend(Backend):
    """Keeps the last ``keep`` frames shown and their readouts; ``wait_for(pred)`` polls them."""

    def __init__(self, keep: int = 64):
        self.frames: deque[Frame] = deque(maxlen=keep)
        self.texts: dict = {}
        self.n_shown = 0
        self.closed = False
        self._lock = threading.Lock()

    def show(self, frame: Frame) -> None:
        texts = readouts(frame)
        with self._lock:
            self.frames.append(frame)
            self.texts = texts
            self.n_shown += 1

    def close(self) -> None:
        self.closed = True

    @property
    def last(self) -> Frame | None:
        with self._lock:
            return self.frames[-1] if self.frames else None

    def wait_for(self, pred, timeout: float = 30.0, poll: float = 0.05):
        """The first frame shown for which ``pred(frame)`` holds, polled until ``timeout`` [s];
        raises TimeoutError naming the last frame seen."""
        end = time.monotonic() + timeout
        while True:
            f = self.last
            if f is not None and pred(f):
                return f
            if time.monotonic() > end:
                raise TimeoutError(f"no frame matched in {timeout} s; last: "
                                   f"{None if f is None else readouts(f)}")
            time.sleep(poll)


def null_viewer(stream, rate: float = 30.0) -> Viewer:
    """A Viewer of ``stream`` on a NullBackend (``viewer.backend`` is the backend)."""
    return Viewer(stream, NullBackend(), rate)
