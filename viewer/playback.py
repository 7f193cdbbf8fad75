"""Playback of a run file in wall time: a stream like ``frames.LiveSource`` for the viewers."""

from __future__ import annotations

import threading
import time

import numpy as np

from .frames import FileSource, Frame


class Player:
    """Plays a FileSource back in wall time: the same ``latest()`` as a LiveSource.

    ``speed``: simulated seconds per wall second; ``seek(i)`` jumps to frame i; ``loop``: start
    again after the last frame.
    """

    kind = "file"

    def __init__(self, source: FileSource, speed: float = 1.0, loop: bool = True):
        self.source = source
        self.info = source.info
        self.speed = float(speed)
        self.loop = loop
        self.paused = False
        self.error = None
        self._lock = threading.Lock()
        self._t0_wall = time.perf_counter()
        self._t0_sim = float(source.times[0])
        self._cache: Frame | None = None

    def start(self) -> "Player":
        return self

    def stop(self):
        pass

    def index(self) -> int:
        with self._lock:
            if self.paused:
                t = self._t0_sim
            else:
                t = self._t0_sim + (time.perf_counter() - self._t0_wall) * self.speed
            times = self.source.times
            if t > times[-1] + 0.5 * self.source.frame_dt:
                if self.loop and not self.paused:
                    self._t0_wall, self._t0_sim, t = time.perf_counter(), float(times[0]), float(times[0])
                else:
                    t = float(times[-1])
            return int(min(np.searchsorted(times, t + 1e-9, side="right") - 1, len(times) - 1))

    def seek(self, i: int):
        with self._lock:
            self._t0_sim = float(self.source.times[int(np.clip(i, 0, self.source.n_frames - 1))])
            self._t0_wall = time.perf_counter()

    def pause(self):
        i = self.index()
        with self._lock:
            self.paused = True
            self._t0_sim = float(self.source.times[i])

    def resume(self):
        with self._lock:
            self.paused = False
            self._t0_wall = time.perf_counter()

    def latest(self) -> Frame:
        i = max(self.index(), 0)
        if self._cache is None or self._cache.index != i:
            f = self.source.frame(i)
            f.paused = self.paused
            self._cache = f
        return self._cache

    def power_history(self, max_points: int = 400):
        return self.source.power_history(self.latest().time, max_points)
