"""The host's side of the collision events: the kernels append ended events to a buffer
(one row per CPU thread); ``EventLog`` sizes it, drains it, and reads the events still
open from the contact slots (kernels/events.py, the columns of warpmill/schema.py)."""

from __future__ import annotations

import numpy as np
import warp as wp

from warpmill.kernels.events import Event

from . import streams
from .schema import KIND_BALL_BALL, element_kind


class EventLog:
    """Collision events of a Simulation (only used when its kernels log events)."""

    def __init__(self, sim):
        self.sim = sim
        self.ended: list[np.ndarray] = []
        """Events drained from the device, not taken yet."""
        self.n_drains = 0
        """Drains that found events (at samples, or when the buffer could fill)."""

    def _most(self, steps: int) -> int:
        """The most events the slots of all balls can end in ``steps`` steps (a slot ends at
        most one event per two steps)."""
        sim = self.sim
        return sim.model.n_balls * (sim.nbr_cap + sim.n_slots) * ((steps + 1) // 2 + 1)

    def size_buffer(self):
        """Room (per CPU thread) for what the slots can end in ``DRAIN_EVERY`` steps (at least
        one flag-check interval K) plus one more interval: the flags are looked at every K
        steps, and ``drain_if_full`` drains once less than K steps' worth is left, so the
        buffer cannot overflow however rarely it is drained.  Returns whether it was re-made."""
        sim = self.sim
        k = max(getattr(sim, "check_every", 1), getattr(sim, "steps_per_launch", 1))  # (1 while being made)
        if getattr(sim, "pipeline", False):
            k *= 2  # a pipelined look sees the fill one interval late
        self.margin = self._most(k)
        need = self._most(max(k, sim.drain_every)) + self.margin
        if sim.acc.ev_buf.shape[1] >= need:
            return False
        self.drain()
        sim.acc.ev_buf = wp.zeros((2, need), dtype=Event, device=sim.device)
        return True

    def could_fill(self, counts: np.ndarray) -> bool:
        """Whether a buffer filled to ``counts`` could overflow in the steps to the next look."""
        return bool(counts.max() > self.sim.acc.ev_buf.shape[1] - self.margin)

    def drain_if_full(self, counts: np.ndarray):
        """At a flag check, with ``counts`` the buffer's fill now: drain it when the next K
        steps could overflow it."""
        if self.could_fill(counts):
            self.drain(counts)

    def drain(self, counts: np.ndarray | None = None):
        """Move the events ended since the last drain to the host (``counts``: the buffer's
        fill, if already read); only the filled part of the buffer is copied."""
        acc = self.sim.acc
        streams.quiet(self.sim.device)
        if counts is None:
            counts = acc.ev_count.numpy()
        if counts.any():
            cap = acc.ev_buf.shape[1]
            if counts.max() > cap:  # cannot happen by the sizing above; never drop silently
                raise RuntimeError(f"collision event buffer overflow ({counts.max()} > {cap})")
            self.ended.extend(acc.ev_buf[s][: int(counts[s])].numpy().copy() for s in range(2) if counts[s])
            acc.ev_count.zero_()
            self.n_drains += 1

    def take(self, close_open: bool = False) -> np.ndarray:
        """Events recorded so far, then cleared; ``close_open``: also those still open, closed now.
        In the order of their end (t1), then world, kind, ball and partner: the kernels append
        with an atomic counter, so on a GPU the buffer's order changes from run to run; this
        order does not (a contact ends at most one event a step)."""
        self.drain()
        out, self.ended = self.ended, []
        if close_open:
            out.append(self.open_events())
        if not out:
            return np.zeros(0, dtype=Event.numpy_dtype())
        ev = np.concatenate(out)
        return ev[np.lexsort((ev["j"], ev["i"], ev["kind"], ev["world"], ev["t1"]))]

    def open_events(self) -> np.ndarray:
        """The events in progress in the active worlds (not removed), closed at the current time."""
        sim = self.sim

        def rows(kind, ii, jj, state, kk):
            ev = np.zeros(len(ii), dtype=Event.numpy_dtype())
            ev["kind"], ev["i"], ev["j"] = kind, ii, jj
            for f in ("t0", "e_imp", "dn", "dt"):
                ev[f] = state[f][ii, kk]
            return ev

        na = sim.n_active  # a retired world's events were closed when it retired
        lst = sim.lists[sim.nlist]
        nb, sb = lst.nbr.numpy()[:na], lst.events.numpy()[:na]
        live = np.arange(nb.shape[1])[None, :] < lst.count.numpy()[:na, None]
        ii, kk = np.nonzero((sb["t0"] >= 0) & live)
        ball = rows(KIND_BALL_BALL, ii, nb[ii, kk], sb, kk)
        sw, ids = sim.walls.events.numpy()[:na], sim.walls.wall_id.numpy()[:na]
        ii, kk = np.nonzero((ids >= 0) & (sw["t0"] >= 0))
        elem = ids[ii, kk]
        out = np.concatenate([ball, rows(element_kind(elem), ii, elem, sw, kk)])
        out["world"] = sim.ball_world_np[out["i"]]
        out["t1"] = sim.time
        return out

    def retire(self, first_ball: int):
        """Close now the open events of balls first_ball .. n-1 (a world that stops)."""
        sim = self.sim
        ev = self.open_events()
        self.ended.append(ev[ev["i"] >= first_ball])
        for arr in (sim.lists[sim.nlist].events, sim.walls.events):
            a = arr.numpy()
            a["t0"][first_ball:] = -1.0
            arr.assign(a)
