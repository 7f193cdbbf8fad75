"""Collision events for the impact energy spectra (compiled in only when asked for).

An event runs from a contact's first touch to its separation.  While it is open
its state lives beside the contact (per Verlet-list entry for ball-ball pairs,
tracked on the i < j side only; per liner slot for ball-liner contacts) and
collects the energy dissipated in the normal and tangential directions.  When
the contact ends, the event is appended to an output buffer with an atomic
counter; the engine drains the buffer often enough that it cannot fill (each
slot ends at most one event per two steps).

Event kinds: 0 ball-ball, 1 ball-lifter (lifter faces, corners, polyline liner),
2 ball-shell, 3 ball-end wall.
"""

import functools

import warp as wp

KIND_BALL_BALL = 0
KIND_BALL_LIFTER = 1
KIND_BALL_SHELL = 2
KIND_BALL_ENDWALL = 3
KIND_NAMES = ("ball-ball", "ball-lifter", "ball-shell", "ball-endwall")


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


@wp.struct
class Event:
    kind: wp.int32
    world: wp.int32
    i: wp.int32
    j: wp.int32
    """Partner: ball index (ball-ball) or liner element id."""
    t0: wp.float64
    t1: wp.float64
    e_imp: wp.float64
    dn: wp.float64
    dt: wp.float64


@functools.cache
def make_event_funcs():
    @wp.func
    def closed_state() -> EventState:
        s = EventState()
        s.t0 = wp.float64(-1.0)
        s.e_imp = wp.float64(0.0)
        s.dn = wp.float64(0.0)
        s.dt = wp.float64(0.0)
        return s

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

    return closed_state, emit
