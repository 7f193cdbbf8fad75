"""Two CPU threads over one launch: the balls split in two ranges, each launched by its
own thread (Warp releases the GIL during a CPU launch).

The step kernel is gather-only (thread i writes ball i only), so the result does not
depend on where the split falls; it is moved so that both threads take as long.  The half
list's pair pass writes both balls of a pair, into the part of the lower ball's range: it
splits where its parts meet (``run(..., at=)``), the same for one thread and two.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

_CALLED_ONCE: set = set()
"""CPU kernels (by id) already run once in this process.  Warp's CPU backend JIT-links a
kernel's code on its first call; two threads making that first call at once crash the
process (SIGSEGV in the worker, seen on the slab step kernel).  The first call of every
kernel is therefore made from one thread, both halves in turn; later calls run in parallel."""


def first_call(kernel, fn):
    """Make the first call of ``kernel`` in this process, ``fn()``, from this thread alone (see
    ``_CALLED_ONCE``); later calls do nothing here."""
    if id(kernel) not in _CALLED_ONCE:
        fn()
        _CALLED_ONCE.add(id(kernel))


class Split:
    """Runs fn(offset, count, slot) over balls 0 .. n-1 on one thread or two (slot: the
    thread's row of the flag and event buffers, 0 or 1)."""

    def __init__(self, threads: int, n: int):
        self.threads = int(threads)
        self._pool = ThreadPoolExecutor(1) if self.threads == 2 else None
        self.reset(n)

    def reset(self, n: int):
        """Balls 0 .. n-1 from now on (the active worlds'); the split starts at the middle."""
        self.n = int(n)
        self.at = max(1, self.n // 2)
        """First ball of the second thread's range."""
        self._times = np.zeros(2)

    def run(self, fn, kernel, timed: bool = False, at: int | None = None):
        """``kernel``: the Warp kernel fn launches (its first call in the process runs on one
        thread); ``timed``: the two halves' times feed ``balance``; ``at``: split there
        instead (a kernel whose parts must fall where the data says, the half list's pairs)."""
        n, half = self.n, (self.at if at is None else int(at))
        if self.threads != 2 or n < 2 or not 0 < half < n:
            fn(0, n, 0)
        elif id(kernel) not in _CALLED_ONCE:
            fn(0, half, 0)
            fn(half, n - half, 1)
            _CALLED_ONCE.add(id(kernel))
        elif timed:
            def worker():
                t = time.perf_counter()
                fn(half, n - half, 1)
                return time.perf_counter() - t

            fut = self._pool.submit(worker)
            t0 = time.perf_counter()
            fn(0, half, 0)
            self._times += (time.perf_counter() - t0, fut.result())
        else:
            fut = self._pool.submit(fn, half, n - half, 1)
            fn(0, half, 0)
            fut.result()

    def both(self, fn0, fn1, kernel, timed: bool = False):
        """Run fn0() here and fn1() on the second thread at once (two parts that meet inside
        ``kernel``; the first call of ``kernel`` in the process must have been made from one
        thread, ``first_call``); ``timed``: their times feed ``balance`` (two parts that meet
        at a barrier differ by what they do after it)."""
        assert self.threads == 2 and id(kernel) in _CALLED_ONCE

        def worker():
            t = time.perf_counter()
            fn1()
            return time.perf_counter() - t

        fut = self._pool.submit(worker)
        t0 = time.perf_counter()
        try:
            fn0()
            t_a = time.perf_counter() - t0
        finally:
            t_b = fut.result()
        if timed:
            self._times += (t_a, t_b)

    def add_times(self, t_a: float, t_b: float):
        """Add what the two halves of the balls took (any unit) since the last ``balance``."""
        self._times += (t_a, t_b)

    def balance(self):
        """Move the split so that both threads take as long, from the halves' times since the
        last call (each half's cost spread evenly over its balls).  A ball's work is mostly
        its touching contacts, and a settled charge is dense at the bottom, where the fill
        put the first balls: an even split by count gave one thread 60 % of the step."""
        t_a, t_b = self._times
        n, half = self.n, self.at
        if self.threads != 2 or n < 2 or t_a <= 0 or t_b <= 0:
            return
        goal = 0.5 * (t_a + t_b)
        at = goal / (t_a / half) if t_a > goal else half + (goal - t_a) / (t_b / (n - half))
        self.at = int(min(max(round(at), 1), n - 1))
        self._times = np.zeros(2)

    def close(self):
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
