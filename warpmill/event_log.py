"""The host's side of the collision events: the kernels append ended events to a buffer
(one row per CPU thread); ``EventLog`` sizes it, drains it, and reads the events still
open from the contact slots (kernels/events.py, the columns of warpmill/schema.py)."""

from __future__ import annotations

import numpy as np
import warp as wp

from warpmill.kernels.events import Event

from .schema import KIND_BALL_BALL, element_kind


class EventLog:
    """Collision events of a Simulation (only used when its kernels log events)."""

    def __init__(self, sim):
        self.sim = sim
        self.ended: list[np.ndarray] = []
        """Events drained from the device, not taken yet."""

    def size_buffer(self):
        """Room for every event the slots can end between two drains: a slot ends at most one
        event per two steps, so the buffer cannot overflow.  Returns whether it was re-made."""
        sim = self.sim
        per_thread = sim.model.n_balls * (sim.nbr_cap + sim.n_slots) * ((sim.drain_every + 1) // 2 + 1)
        if sim.acc.ev_buf.shape[1] >= per_thread:
            return False
        self.drain()
        sim.acc.ev_buf = wp.zeros((2, per_thread), dtype=Event, device=sim.device)
        return True

    def drain(self):
        """Move the events ended since the last drain to the host."""
        acc = self.sim.acc
        counts = acc.ev_count.numpy()
        if counts.any():
            cap = acc.ev_buf.shape[1]
            if counts.max() > cap:  # cannot happen by the sizing above; never drop silently
                raise RuntimeError(f"collision event buffer overflow ({counts.max()} > {cap})")
            buf = acc.ev_buf.numpy()
            self.ended.extend(buf[s, : counts[s]].copy() for s in range(2) if counts[s])
            acc.ev_count.zero_()

    def take(self, close_open: bool = False) -> np.ndarray:
        """Events recorded so far, then cleared; ``close_open``: also those still open, closed now."""
        self.drain()
        out, self.ended = self.ended, []
        if close_open:
            out.append(self.open_events())
        if not out:
            return np.zeros(0, dtype=Event.numpy_dtype())
        return np.concatenate(out)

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
