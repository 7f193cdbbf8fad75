"""The device's own loop over steps (``Simulation(device_loop=True)``): a graph that repeats
an iteration of ``loop_steps`` steps (2, 4 or 8) while no liner slot overflowed, the
collision-event buffer has room for another iteration, and iterations are left.  When a ball
has moved past the rebuild trigger, the loop rebuilds the Verlet list itself
(``rebuild_in_loop``: a conditional branch of the graph, ``Simulation._loop_rebuild``) and goes
on; it stops for the host only when the rebuilt rows overflow their capacity (the host grows
them), a slot overflows, the buffer must be drained, or at the end of the call.  So a sample interval of the turning mill is one wait, not one per rebuild.

The loop's control words sit behind the flags in the flags array (``warpmill/state.py``):
``flags[LOOP_GO]`` the condition (``wp.capture_while`` reads it), ``flags[LOOP_LEFT]`` the
iterations still to make, ``flags[LOOP_DONE]`` the iterations made, ``flags[LOOP_REBUILD]`` the
condition of the rebuild branch (``wp.capture_if``), ``flags[LOOP_BUILD_MAX]`` the longest row a
rebuild found, ``flags[LOOP_REBUILDS]`` the rebuilds the loop made.
"""

import functools

import warp as wp

MOVE_FLAGS = slice(0, 2)
OVERFLOW_FLAGS = slice(2, 4)
EVENT_COUNTS = slice(4, 6)
LOOP_GO = 6
LOOP_LEFT = 7
LOOP_DONE = 8
LOOP_REBUILD = 9
LOOP_BUILD_MAX = 10
LOOP_REBUILDS = 11
FLAG_WORDS = 12
LOOP_CONTROL = FLAG_WORDS - LOOP_GO
"""Control words the host sets before a loop (from ``LOOP_GO`` on)."""
"""The flags array: the rebuild flags, slot-overflow flags and event counts (one word per CPU
thread each, the slices above; ``loop_check`` reads words 0-5), then the loop's control words."""


@functools.cache
def make_loop_check():
    """The kernel that ends a loop iteration: count the iteration made, and go on only while
    iterations are left and no flag asks the host for work (``ev_limit``: the most events the
    buffer may hold with room for another iteration).  A rebuild flag asks the host only without
    ``rebuild_in_loop``; with it, the loop goes on through its rebuild branch
    (``flags[LOOP_REBUILD]``) unless something else stops it, when the host rebuilds as before."""

    @wp.kernel(module="unique")
    def loop_check(flags: wp.array(dtype=wp.int32), ev_limit: int, rebuild_in_loop: int):
        left = flags[LOOP_LEFT] - 1
        flags[LOOP_LEFT] = left
        flags[LOOP_DONE] = flags[LOOP_DONE] + 1
        stop = int(0)
        if left <= 0:
            stop = 1
        if flags[2] != 0 or flags[3] != 0:
            stop = 1
        if flags[4] > ev_limit or flags[5] > ev_limit:
            stop = 1
        moved = flags[0] != 0 or flags[1] != 0
        rebuild = int(0)
        if moved:
            if rebuild_in_loop != 0 and stop == 0:
                rebuild = 1
            else:
                stop = 1
        flags[LOOP_REBUILD] = rebuild
        flags[LOOP_GO] = 1 - stop

    return loop_check


@functools.cache
def make_rebuild_done():
    """The kernel that ends the loop's rebuild: when no row overflowed (the longest, ``flags[
    LOOP_BUILD_MAX]``, fits ``cap``) the new rows are in (``list_commit``), the rebuild flags are
    cleared and the rebuild counted; else the loop stops with the flags set, and the host grows
    the rows and rebuilds from the list that is still current."""

    @wp.kernel(module="unique")
    def rebuild_done(flags: wp.array(dtype=wp.int32), cap: int):
        if flags[LOOP_BUILD_MAX] <= cap:
            flags[0] = 0
            flags[1] = 0
            flags[LOOP_REBUILDS] = flags[LOOP_REBUILDS] + 1
        else:
            flags[LOOP_GO] = 0
        flags[LOOP_BUILD_MAX] = 0
        flags[LOOP_REBUILD] = 0

    return rebuild_done
