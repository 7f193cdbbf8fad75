"""One launch a step for each of two CPU threads: the pair pass and the step, with a barrier
between them inside the kernel.

A half list's step is two passes (the pairs, then each ball's step, which reads what every
pair added), so two CPU threads must meet between them.  Meeting in Python costs an OS
wake-up each time (~100-140 us on the 2-core VM, against ~0.7 ms a thread for the whole
step of the headline mill): here each thread runs one kernel a step, ``thread_step``, that
loops over its part of the pairs, waits at a spin barrier for the other thread (native
atomics, the GIL released), then loops over its range of balls.  What each ball computes,
and in what order the sums are added, is what the two kernels do: one and two threads agree
bit for bit.

The barrier is a counter per thread: a thread increments its own and spins until the other's
has caught up.  It spins at most ``BARRIER_SPIN_LIMIT`` pauses (seconds); past that it sets
the error word and goes on, so a lost thread ends in an error the host raises, never a hang.
CPU only (the snippet is host C++).
"""


import functools

import warp as wp

from .ball_ball import make_pair_pass
from .features import Features
from .step import make_step_funcs
from .types import make_types

BARRIER_SPIN_LIMIT = 1 << 30
"""Pause instructions a thread waits at the barrier before it gives up (~15 s)."""
BARRIER_ERROR = 2
"""Index of the error word in the barrier array (after the two counters)."""


@wp.func_native("""
int mine = __atomic_add_fetch(flags.data + me, 1, __ATOMIC_ACQ_REL);
long long n = 0;
while (__atomic_load_n(flags.data + (1 - me), __ATOMIC_ACQUIRE) < mine) {
#if defined(__x86_64__) || defined(_M_X64) || defined(__i386__)
    __builtin_ia32_pause();
#endif
    if (++n > limit) {
        __atomic_store_n(flags.data + 2, 1, __ATOMIC_RELEASE);
        break;
    }
}
""")
def barrier(flags: wp.array(dtype=wp.int32), me: int, limit: wp.int64):  # noqa: ARG001
    """Meet the other thread: count this thread's arrival in flags[me], wait for flags[1 - me]."""
    ...


@functools.cache
def make_thread_step_kernel(feat: Features):
    """``thread_step``: one CPU thread's share of a half-list step (launched with dim = 1)."""
    float_t = feat.float_t
    T = make_types(feat)
    _pairs, pair_ball = make_pair_pass(feat)
    _step, step_ball = make_step_funcs(feat)

    @wp.kernel(module="unique")
    def thread_step(
        pair_offset: int,
        pair_count: int,
        order: wp.array(dtype=int),
        step_offset: int,
        step_count: int,
        me: int,
        meet: int,
        spin_limit: wp.int64,
        flags: wp.array(dtype=wp.int32),
        half_skin: float_t,
        model: T.Model,
        state_in: T.State,
        nlist: T.NeighborList,
        walls: T.WallContacts,
        acc_out: T.Accumulators,
        state_out: T.State,
        sums: T.PairSums,
    ):
        """Thread ``me`` (0 or 1, also its flag and event slot): the pairs of balls
        order[pair_offset : pair_offset + pair_count], the barrier (``meet`` = 0 skips it:
        the warm-up call; ``spin_limit``: BARRIER_SPIN_LIMIT), then the step of balls
        step_offset .. + step_count."""
        step_index = state_in.clock[0]
        for q in range(pair_count):
            pair_ball(order[pair_offset + q], me, step_index, model, state_in, nlist, acc_out, sums)
        if meet != 0:
            barrier(flags, me, spin_limit)
        for q in range(step_count):
            step_ball(step_offset + q, me, step_index, half_skin, model, state_in, nlist, walls, acc_out, state_out,
                      sums)

    return thread_step
