"""When the host looks at the flags the step kernels raise, and what it does then.

The step kernel sets a rebuild flag when a ball has moved past the trigger since the list
was built, a slot-overflow flag when a ball touches more liner elements than it has slots,
and counts the ended collision events it buffers.  ``FlagLooks`` (a part of
``warpmill.engine.Simulation``) looks at them every ``check_every`` steps: every step on the
CPU (host memory), every K steps on a GPU with a trigger lowered by the distance a ball can
travel in K steps (lazy flags), and optionally pipelined (the flags of one interval are
acted on while the device runs the next, with a two-interval margin).
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp

from warpmill.kernels.loop import EVENT_COUNTS, MOVE_FLAGS, OVERFLOW_FLAGS

from . import streams

LOOP_STEPS = (2, 4, 8)
"""Steps a device loop may make between two of its looks at the flags (``Simulation(device_loop=
True)``): the most of these that the lazy flags' interval K allows (``iteration_steps``), so
that the look's overhead (a kernel and the graph's conditional nodes) is shared by more steps
while the lowered trigger keeps at least half the skin's half."""


def iteration_steps(k_lazy: int, allowed=LOOP_STEPS) -> int:
    """Steps an iteration of the device loop makes: the largest of ``allowed`` within the lazy
    flags' interval ``k_lazy`` (its trigger margin), at least the smallest."""
    fit = [k for k in allowed if k <= k_lazy]
    return max(fit) if fit else min(allowed)


DRAIN_EVERY = 8
"""The ended-event buffer holds what the slots can end in this many steps at least (and in
one more flag-check interval); it is drained when it could fill before the next check
(``EventLog.drain_if_full``), and at every sample."""


class FlagLooks:
    """The flag checks of a Simulation (see the module docstring)."""

    def _set_check_interval(self):
        """How often the host looks at the rebuild and overflow flags.

        CPU: every step (the flags are host memory).  GPU: every K steps, to keep the
        host from waiting on the device each step.  Then the kernel's rebuild trigger
        is lowered from skin/2 to skin/2 - K v_b dt, with v_b = 1.5 x the fastest physical
        speed in the mill (liner tip speed + free fall across the diameter; the guards
        stop a run at 3x): no ball can cross the remaining margin between two looks.  A
        device loop looks on the device after every iteration of its loop, K = ``loop_steps``
        steps (``iteration_steps(K)``, or the caller's)."""
        m = self.model
        k = 1
        if self.lazy_flags or self.device_loop:
            g = -m.gravity[1]
            r_out = max(gm.outer_radius for gm in m.liners)
            w_max = max(float(np.max(np.abs(self.omega_np))), max(abs(s.omega()) for s in self.scenes))
            v_b = 1.5 * (w_max * r_out + math.sqrt(4 * g * r_out) + 1e-3)
            # a pipelined look acts one interval late: the margin covers two intervals
            lag = 2 if self.pipeline else 1
            k = int(max(1, min(64, 0.25 * m.skin / (lag * v_b * self.dt))))
            if self.device_loop:
                # the device looks after each iteration of its loop (kernels/loop.py): a ball may
                # make the iteration's other steps after it crossed the trigger
                k = self.loop_steps_asked or iteration_steps(k)
                self.loop_steps = k
            self.trigger = 0.5 * m.skin - lag * k * v_b * self.dt
        else:
            self.trigger = 0.5 * m.skin
        self.check_every = k
        if self.features.events:
            self.drain_every = max(DRAIN_EVERY, k)
            self._size_event_buffer()
        self._forget_launches()

    def _post_check(self):
        """Pipelined look at the flags: queue their copy (for the interval just queued) and
        act on the copy of the interval before, which the device finished while it runs
        this one.  When that copy asks for a rebuild, slot growth or a drain, everything
        queued is waited for and the flags are read fresh (``_check_flags``); the copy of
        this interval is then dropped."""
        slot, self._ck = self._ck, 1 - self._ck
        self._copy_flags(self._ck_host[slot])
        if not self.device.is_cpu:
            self.device.stream.record_event(self._ck_events[slot])
        prev, self._pending = self._pending, slot
        if prev is not None:
            self._resolve(prev)

    def _resolve(self, slot: int):
        if self._ck_events[slot] is not None:
            streams.wait_stream(self.device, self._ck_events[slot])
        move, over, counts = self._split_flags(self._ck_host[slot].numpy())
        full = self.features.events and self.event_log.could_fill(counts)
        if move.any() or (self.features.liner_slots and over.any()) or full:
            self._pending = None
            self._check_flags()

    def _resolve_pending(self):
        if self._pending is not None:
            slot, self._pending = self._pending, None
            self._resolve(slot)

    def _copy_flags(self, host):
        """Queue a copy of the flags (all three, one copy) into the host array ``host``."""
        if self.device.is_cpu:
            host.numpy()[:] = self._flags.numpy()
        else:
            wp.copy(host, self._flags)

    def _split_flags(self, flags: np.ndarray):
        """(rebuild flags, slot-overflow flags, event counts) of a copy made by ``_copy_flags``."""
        return flags[MOVE_FLAGS], flags[OVERFLOW_FLAGS], flags[EVENT_COUNTS]

    def _check_flags(self):
        """Rebuild the list when a ball moved past the trigger, grow full liner slots,
        drain the event buffer when it could fill: at the end of every ``check_every`` steps."""
        cpu = self.device.is_cpu
        if cpu:
            move, over, counts = self._move_np, self._overflow_np, self._ev_count_np
        else:  # all in one wait
            self._copy_flags(self._flags_host)
            streams.wait_stream(self.device)
            move, over, counts = self._split_flags(self._flags_np)
        if self.features.events:  # first: a rebuild or a slot growth may drain it and re-make it
            self.event_log.drain_if_full(counts)
        if move.any():
            if cpu:
                self._move_np[:] = 0
            else:
                self.acc.move_flag.zero_()
            self.build_neighbors()
        if self.features.liner_slots and over.any():
            self.acc.overflow.zero_()
            self.n_slot_overflows += 1
            self._grow_slots()
