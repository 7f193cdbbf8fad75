"""Collision events for the impact energy spectra (compiled in only when asked for).

An event runs from a contact's first touch to its separation.  While it is open
its state lives beside the contact (per Verlet-list entry for ball-ball pairs,
tracked on the i < j side only; per liner slot for ball-liner contacts) and
collects the energy dissipated in the normal and tangential directions.  When
the contact ends, the event is appended to an output buffer with an atomic
counter; the engine drains the buffer often enough that it cannot fill (each
slot ends at most one event per two steps).

The kinds and columns are those of ``warpmill/schema.py``; the contacts call
``touch`` while a contact lasts and ``close`` when it ends.
"""

import functools
from typing import NamedTuple

import warp as wp

from warpmill.schema import EVENT_FIELDS, FIRST_ELEMENT_ID, KIND_BALL_ENDWALL, KIND_BALL_LIFTER, KIND_BALL_SHELL, SHELL_ID

_WARP_TYPES = {"i4": wp.int32, "f8": wp.float64}

Event = wp.struct(type("Event", (), {
    "__module__": __name__,
    "__doc__": "One ended collision event: the columns of warpmill.schema.EVENT_FIELDS.",
    "__annotations__": {name: _WARP_TYPES[typ] for name, typ, _, _ in EVENT_FIELDS},
}))


@wp.struct
class EventState:
    t0: wp.float64
    """Time of first touch [s]; < 0 when no event is open."""
    e_imp: wp.float64
    """Impact energy 1/2 m* v_n^2 at first touch [J]."""
    dn: wp.float64
    """Normal dissipation so far [J]."""
    dt: wp.float64
    """Tangential dissipation so far [J]."""


class EventFuncs(NamedTuple):
    closed_state: object
    touch: object
    liner_kind: object
    close: object


@functools.cache
def make_event_funcs() -> EventFuncs:
    @wp.func
    def closed_state() -> EventState:
        s = EventState()
        s.t0 = wp.float64(-1.0)
        s.e_imp = wp.float64(0.0)
        s.dn = wp.float64(0.0)
        s.dt = wp.float64(0.0)
        return s

    @wp.func
    def touch(s: EventState, fresh: bool, t_now: wp.float64, e_imp: wp.float64, dn: wp.float64,
              dt: wp.float64) -> EventState:
        """One step of a lasting contact: opens the event on the first touch (``fresh``, or no
        event open), then adds the step's normal and tangential dissipation [J]."""
        if fresh or s.t0 < wp.float64(0.0):
            s.t0 = t_now
            s.e_imp = e_imp
            s.dn = wp.float64(0.0)
            s.dt = wp.float64(0.0)
        s.dn = s.dn + dn
        s.dt = s.dt + dt
        return s

    @wp.func
    def liner_kind(elem: int) -> int:
        """Event kind of a contact with liner element ``elem``."""
        if elem == SHELL_ID:
            return KIND_BALL_SHELL
        if elem < FIRST_ELEMENT_ID:
            return KIND_BALL_ENDWALL
        return KIND_BALL_LIFTER

    @wp.func
    def emit(
        buf: wp.array2d(dtype=Event),
        count: wp.array(dtype=int),
        slot: int,
        kind: int,
        world: int,
        i: int,
        j: int,
        s: EventState,
        t1: wp.float64,
    ):
        k = wp.atomic_add(count, slot, 1)
        if k < buf.shape[1]:
            e = Event()
            e.kind = kind
            e.world = world
            e.i = i
            e.j = j
            e.t0 = s.t0
            e.t1 = t1
            e.e_imp = s.e_imp
            e.dn = s.dn
            e.dt = s.dt
            buf[slot, k] = e

    @wp.func
    def close(
        s: EventState,
        leftover: wp.float64,
        buf: wp.array2d(dtype=Event),
        count: wp.array(dtype=int),
        slot: int,
        kind: int,
        world: int,
        i: int,
        j: int,
        t1: wp.float64,
    ) -> EventState:
        """The contact ended: book the spring energy lost with it (``leftover`` [J]) as
        tangential dissipation, write the event out, return a closed state."""
        if s.t0 >= wp.float64(0.0):
            s.dt = s.dt + leftover
            emit(buf, count, slot, kind, world, i, j, s, t1)
        return closed_state()

    return EventFuncs(closed_state, touch, liner_kind, close)
