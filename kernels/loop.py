"""The device's own loop over steps (``Simulation(device_loop=True)``): a graph that repeats
two steps while no ball has moved past the rebuild trigger, no liner slot overflowed, the
collision-event buffer has room for two more steps, and steps are left, so the host waits on
the device only when the list must be rebuilt (or the slots grown, or the buffer drained) and
at the end of the call, not every K steps.

The loop's control words sit behind the flags in the flags array (``warpmill/state.py``):
``flags[LOOP_GO]`` the condition (``wp.capture_while`` reads it), ``flags[LOOP_LEFT]`` the
pairs of steps still to make, ``flags[LOOP_DONE]`` the pairs made.
"""

import functools

import warp as wp

MOVE_FLAGS = slice(0, 2)
OVERFLOW_FLAGS = slice(2, 4)
EVENT_COUNTS = slice(4, 6)
LOOP_GO = 6
LOOP_LEFT = 7
LOOP_DONE = 8
FLAG_WORDS = 9
"""The flags array: the rebuild flags, slot-overflow flags and event counts (one word per CPU
thread each, the slices above; ``loop_check`` reads words 0-5), then the loop's control words."""


@functools.cache
def make_loop_check():
    """The kernel that ends a loop iteration: count the pair of steps made, and go on only
    while steps are left and no flag asks the host for work (``ev_limit``: the most events the
    buffer may hold with room for two more steps)."""

    @wp.kernel(module="unique")
    def loop_check(flags: wp.array(dtype=wp.int32), ev_limit: int):
        left = flags[LOOP_LEFT] - 1
        flags[LOOP_LEFT] = left
        flags[LOOP_DONE] = flags[LOOP_DONE] + 1
        go = int(1)
        if left <= 0:
            go = 0
        if flags[0] != 0 or flags[1] != 0 or flags[2] != 0 or flags[3] != 0:
            go = 0
        if flags[4] > ev_limit or flags[5] > ev_limit:
            go = 0
        flags[LOOP_GO] = go

    return loop_check
