"""One launch a step for each of two CPU threads: the pair pass and the step, with a barrier
between them inside the kernel.

A half list's step is two passes (the pairs, then each ball's step, which reads what every
pair added), so two CPU threads must meet between them, and again before the next step.  Meeting in Python costs an OS
wake-up each time (~100-140 us on the 2-core VM, against ~0.7 ms a thread for the whole
step of the headline mill): here each thread runs one kernel for up to
``STEPS_PER_LAUNCH`` steps, ``thread_step``, that loops over its part of the pairs, waits
at a spin barrier for the other thread (native atomics, the GIL released), loops over its
range of balls, and meets the other again before the next step; it stops early after a
step that asks the host for a list rebuild, so the host still acts after that very step.  What each ball computes,
and in what order the sums are added, is what the two kernels do: one and two threads agree
bit for bit.

One thread runs the same kernel alone (``meet`` = 0: all the pairs, then all the balls, no
meetings): up to ``STEPS_PER_LAUNCH`` steps for one hand-off from Python instead of two
launches and a look at the flags a step, still stopping after the step that set a flag, so
the list is rebuilt after the same steps as with a launch a step.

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
STEPS_PER_LAUNCH = 8
"""Most steps one launch of each thread makes (one Python hand-off, ~130 us, per launch)."""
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


@wp.func_native("""
#if defined(__x86_64__) || defined(_M_X64) || defined(__i386__)
return (double)__builtin_ia32_rdtsc();
#else
return 0.0;
#endif
""")
def cycles() -> wp.float64:
    """The CPU's time-stamp counter (0 where there is none): what a thread's share of a step
    costs, without the waits at the barriers, for balancing the split."""
    ...


@functools.cache
def make_thread_step_kernel(feat: Features):
    """``thread_step``: one CPU thread's share of a half-list step (launched with dim = 1)."""
    float_t = feat.float_t
    T = make_types(feat)
    _pairs, pair_ball = make_pair_pass(feat)
    _step, step_ball, _liner = make_step_funcs(feat)

    @wp.func
    def one_step(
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
    ) -> wp.float64:
        """One step of this thread's share; returns the cycles its balls' step took."""
        step_index = state_in.clock[0]
        for q in range(pair_count):
            pair_ball(order[pair_offset + q], me, step_index, model, state_in, nlist, acc_out, sums)
        if meet != 0:
            barrier(flags, me, spin_limit)
        t0 = cycles()
        for q in range(step_count):
            step_ball(step_offset + q, me, step_index, half_skin, model, state_in, nlist, walls, acc_out, state_out,
                      sums)
        return cycles() - t0

    @wp.func
    def must_stop(acc_out: T.Accumulators, flags: wp.array(dtype=wp.int32)) -> bool:
        """A step asked the host for a list rebuild or more liner slots (or a thread was lost)."""
        stop = flags[2] != 0
        for k in range(acc_out.move_flag.shape[0]):
            if acc_out.move_flag[k] != 0:
                stop = True
        for k in range(acc_out.overflow.shape[0]):
            if acc_out.overflow[k] != 0:
                stop = True
        return stop

    @wp.kernel(module="unique")
    def thread_step(
        pair_offset: int,
        pair_count: int,
        order: wp.array(dtype=int),
        step_offset: int,
        step_count: int,
        me: int,
        meet: int,
        n_steps: int,
        stop_on_flags: int,
        spin_limit: wp.int64,
        flags: wp.array(dtype=wp.int32),
        done: wp.array(dtype=wp.int32),
        work: wp.array(dtype=wp.float64),
        half_skin: float_t,
        model: T.Model,
        state_a: T.State,
        nlist: T.NeighborList,
        walls: T.WallContacts,
        acc_out: T.Accumulators,
        state_b: T.State,
        sums: T.PairSums,
    ):
        """Thread ``me`` (0 or 1, also its flag and event slot), up to ``n_steps`` steps from
        state_a (the states alternate): in each, the pairs of balls order[pair_offset :
        pair_offset + pair_count], the barrier (``meet`` = 0 skips the barriers: one thread
        alone, or the warm-up call with empty ranges; ``spin_limit``: BARRIER_SPIN_LIMIT), then the step of balls step_offset .. +
        step_count.  Between two steps both threads meet again and, with ``stop_on_flags``,
        stop after a step that set a rebuild or slot-overflow flag (both read the flags
        after the meeting, before either can set one again: the flags are set only in the
        balls' step, after the next meeting), so the host acts on them as it would after
        every step.  Writes the steps made into done[me] and adds what its balls' steps took (in
        time-stamp cycles, the waits left out) to work[me]: the threads leave the launch
        together, so its wall time cannot tell which share is the larger.  A step's cycles
        also count the time the system took the core away (a preempted step reads
        milliseconds where a small mill's step takes microseconds, and one such step
        outweighed a whole rebuild interval); so the launch adds its fastest step times
        the steps made: the few steps of one launch cost alike, and preemption only adds."""
        s = int(0)
        least = wp.float64(1.0e300)
        while s < n_steps:
            busy = wp.float64(0.0)
            if s % 2 == 0:
                busy = one_step(pair_offset, pair_count, order, step_offset, step_count, me, meet, spin_limit, flags,
                                half_skin, model, state_a, nlist, walls, acc_out, state_b, sums)
            else:
                busy = one_step(pair_offset, pair_count, order, step_offset, step_count, me, meet, spin_limit, flags,
                                half_skin, model, state_b, nlist, walls, acc_out, state_a, sums)
            least = wp.min(least, busy)
            s += 1
            if s < n_steps:
                if meet != 0:
                    barrier(flags, me, spin_limit)
                if stop_on_flags != 0 and must_stop(acc_out, flags):
                    break
        done[me] = s
        work[me] = work[me] + least * wp.float64(s)

    return thread_step
