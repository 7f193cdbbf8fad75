"""Several batches side by side on one GPU: each on its own CUDA stream, driven by its own
host thread (``StreamShare``).

A study batch on a GPU is bound by the latency of one step (a few thousand balls do not
fill the card), so batches run one after the other leave most of it idle; run side by side
on their own streams, their kernels can overlap on the card.  On the full reference study
on one H100 (2026-12-22), two side by side took 515 s of sweep against about 600 s one
after another, so a sweep runs up to two (``sweep.execute.STREAMS_PER_GPU``, which has the
numbers).

Warp keeps one *current* stream per device, not per thread, and its launches, copies,
fills, allocations and hash-grid builds all go to it.  So the member threads of a share
take turns: a thread holds the share's lock whenever it works (and the device's current
stream is then its own), and lets go of it only while it waits on its own stream
(``wait``), which is where a driving thread spends its time.  A thread waits at the points
where the engine would have waited anyway (a flag look, a read of the state, a rebuild's
row count): the engine calls ``wait_stream`` / ``quiet`` there, which do what they always
did outside a share.  A graph is captured only while no member waits (``capture_guard``):
a capture forbids other threads' synchronising calls.

Outside a share (a CPU run, one batch on a GPU) nothing changes.  A share on the CPU has no
streams (its members take turns at the same points): the tests use it to check that
batches driven side by side give what each gives alone.
"""

from __future__ import annotations

import collections
import threading
from contextlib import contextmanager, nullcontext

import warp as wp

_local = threading.local()


class FairLock:
    """A lock taken in the order asked for: a member that lets go and asks again at once
    queues behind those already waiting (``threading.Lock`` may hand it straight back)."""

    def __init__(self):
        self._cond = threading.Condition()
        self._held = False
        self._queue: collections.deque = collections.deque()

    def acquire(self):
        me = object()
        with self._cond:
            self._queue.append(me)
            while self._held or self._queue[0] is not me:
                self._cond.wait()
            self._queue.popleft()
            self._held = True

    def release(self):
        with self._cond:
            self._held = False
            self._cond.notify_all()

    def __enter__(self):
        self.acquire()
        return self

    def __exit__(self, *exc):
        self.release()


class StreamShare:
    """The lock and the streams of the batches that share one CUDA device."""

    def __init__(self, device):
        self.device = wp.get_device(device)
        self.lock = FairLock()
        self._cond = threading.Condition()
        self._waiting = 0
        self.n_waits = 0
        """Waits with the lock let go, over all members (a diagnostic)."""

    @contextmanager
    def member(self):
        """Run the body as a member: on a stream of its own, holding the lock but while it
        waits.  On leaving, its stream is waited for (its results are on the host)."""
        self.lock.acquire()
        try:
            stream = wp.Stream(self.device) if self.device.is_cuda else None
            prev = getattr(_local, "member", None)
            _local.member = (self, stream)
            self._enter(stream)
            try:
                yield stream
            finally:
                try:
                    self.wait(stream, None)
                finally:
                    _local.member = prev
        finally:
            self.lock.release()

    def _enter(self, stream):
        if stream is not None:
            self.device.set_stream(stream, sync=False)

    def wait(self, stream, event=None):
        """Wait, with the lock let go, for ``event`` (default: all queued on ``stream``)."""
        if event is None and stream is not None:
            event = stream.record_event()
        with self._cond:
            self._waiting += 1
            self.n_waits += 1
        with self.released(stream):
            try:
                if event is not None:
                    wp.synchronize_event(event)
            finally:
                with self._cond:  # no longer waiting before asking for the lock: a capture may hold it
                    self._waiting -= 1
                    self._cond.notify_all()

    @contextmanager
    def released(self, stream):
        """Let go of the lock for the body (host work that uses no Warp call)."""
        self.lock.release()
        try:
            yield
        finally:
            self.lock.acquire()
            self._enter(stream)

    @contextmanager
    def no_waiters(self):
        """Hold off until no member waits (new waits cannot begin: they need the lock, which
        the caller holds)."""
        with self._cond:
            while self._waiting:
                self._cond.wait()
        yield


def _member(device):
    m = getattr(_local, "member", None)
    if m is None or device is None or m[0].device.alias != wp.get_device(device).alias:
        return None
    return m


def wait_stream(device, event=None) -> None:
    """Wait for ``event`` (None: everything queued) on the device's current stream; in a
    share, with its lock let go meanwhile."""
    m = _member(device)
    if m is not None:
        m[0].wait(m[1], event)
    elif event is not None:
        wp.synchronize_event(event)
    else:
        wp.synchronize_stream(device.stream)


def quiet(device) -> None:
    """Before a read that waits on the device: in a share, wait for this member's stream
    first with the lock let go, so that the read itself finds it idle; else nothing."""
    m = _member(device)
    if m is not None:
        m[0].wait(m[1], None)


def released(device):
    """Context for host work that waits on something other than the device (another
    thread's job): in a share, the lock is let go meanwhile."""
    m = _member(device)
    return m[0].released(m[1]) if m is not None else nullcontext()


def capture_guard(device):
    """Context for a graph capture: in a share, none of the others may be waiting meanwhile."""
    m = _member(device)
    return m[0].no_waiters() if m is not None else nullcontext()


def run_side_by_side(device, jobs, n_streams: int):
    """Run callables ``jobs`` (an iterable, consumed as members free up) ``n_streams`` at a
    time, each as a member of one share on ``device``; yields (job, result or exception)
    in the order they end."""
    import queue as _queue

    share = StreamShare(device)
    done: _queue.SimpleQueue = _queue.SimpleQueue()
    it = iter(jobs)
    it_lock = threading.Lock()

    def worker():
        while True:
            with it_lock:
                job = next(it, None)
            if job is None:
                done.put(None)
                return
            try:
                with share.member():
                    res = job()
            except BaseException as e:  # noqa: BLE001  (handed to the caller)
                res = e
            done.put((job, res))

    threads = [threading.Thread(target=worker, name=f"warpmill-stream-{k}", daemon=True) for k in range(n_streams)]
    for t in threads:
        t.start()
    live = len(threads)
    while live:
        item = done.get()
        if item is None:
            live -= 1
        else:
            yield item
    for t in threads:
        t.join()
