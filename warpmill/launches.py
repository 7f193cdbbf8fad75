"""How a Simulation launches its kernels (a part of ``warpmill.engine.Simulation``): the
launches recorded once and replayed (one per kernel, or one of the CPU threads' kernel for
several steps), the two CPU threads' launches and the one thread's (``kernels/two_threads.py``),
and the GPU's graphs of the K steps between two looks at the flags."""

from __future__ import annotations

import warnings

import warp as wp

from warpmill.kernels import two_threads
from warpmill.kernels.loop import (FLAG_WORDS, LOOP_CONTROL, LOOP_DONE, LOOP_GO, LOOP_REBUILD, LOOP_REBUILDS,
                                   make_loop_check, make_rebuild_done)
from warpmill.kernels.neighbors import make_list_commit
from warpmill.kernels.two_threads import BARRIER_ERROR, make_thread_step_kernel

from . import streams
from .threads import first_call


class Launches:
    """The launches of a Simulation (see the module docstring)."""

    def _forget_launches(self):
        """Recorded launches and graphs hold the arrays of their time: drop them after a change."""
        self._launches = {}
        self._graphs = {}
        if hasattr(self, "_barrier_np"):
            self._barrier_np[:] = 0  # no launch in flight: the two threads' counters start again

    def _thread_launch(self, lst: int, me: int, meet: int = 1, n_steps: int = 1, stop: int = 0):
        """Thread ``me``'s share of up to ``n_steps`` half-list steps (``kernels/two_threads.py``):
        its part of the pairs, the barrier, its range of the balls (split where the threads'
        times balance); ``stop``: end after a step that set a flag."""
        key = ("thread", id(self.state), lst, me, meet, n_steps, stop)
        half = (self.split.at, self.pair_at)
        rec = self._launches.get(key)
        if rec is None or rec[1] != half:
            n, at = self.n_active, self.pair_at
            pairs = ((0, at), (at, n - at))[me] if meet else (0, 0)
            balls = ((0, half[0]), (half[0], n - half[0]))[me] if meet else (0, 0)
            rec = self._launches[key] = (self._record_thread_step(lst, pairs, balls, me, meet, n_steps, stop), half)
        rec[0].launch()
        self.launch_counts["thread_step"] += 1

    def _record_thread_step(self, lst: int, pairs: tuple, balls: tuple, me: int, meet: int, n_steps: int,
                            stop: int):
        """A recorded launch of the threads' kernel from the current State with list ``lst``:
        pairs order[pairs[0] : + pairs[1]], then balls balls[0] .. + balls[1], as thread ``me``
        (``meet`` = 0: no meetings, one thread alone)."""
        return wp.launch(self.k_thread, dim=1, device=self.device, record_cmd=True, inputs=[
            pairs[0], pairs[1], self.pair_order, balls[0], balls[1], me, meet, n_steps, stop,
            wp.int64(two_threads.BARRIER_SPIN_LIMIT), self.barrier, self._done, self._work,
            self.float_t(self.trigger), self.dmodel, self.state, self.lists[lst], self.walls, self.acc,
            self.state_next, self.sums])

    def _solo_step(self, lst: int, n_steps: int, stop: int) -> int:
        """Up to ``n_steps`` half-list steps on one CPU thread in one launch of the threads'
        kernel (``kernels/two_threads.py``, alone: all the pairs, then all the balls);
        ``stop``: end after a step that set a flag.  Returns the steps made."""
        if self.k_thread is None:
            self.k_thread = make_thread_step_kernel(self.features)
        key = ("solo", id(self.state), lst, n_steps, stop)
        rec = self._launches.get(key)
        if rec is None:
            everything = (0, self.n_active)
            rec = self._launches[key] = self._record_thread_step(lst, everything, everything, 0, 0, n_steps, stop)
        rec.launch()
        self.launch_counts["solo_step"] += 1
        k = int(self._done_np[0])
        if not 1 <= k <= n_steps:
            raise RuntimeError(f"the CPU thread made {k} steps (asked for {n_steps})")
        return k

    def _two_thread_step(self, lst: int, n_steps: int, stop: int) -> int:
        """Up to ``n_steps`` steps on two threads; returns the steps made."""
        first_call(self.k_thread, lambda: self._thread_launch(lst, 0, meet=0))
        self.split.both(lambda: self._thread_launch(lst, 0, 1, n_steps, stop),
                        lambda: self._thread_launch(lst, 1, 1, n_steps, stop), self.k_thread)
        if self._work_np.min() > 0:  # the balls' shares, timed inside the launch (``balance``)
            self.split.add_times(*self._work_np)
        self._work_np[:] = 0
        if self._barrier_np[BARRIER_ERROR]:
            raise RuntimeError("the two CPU threads lost each other at the barrier of a step (one stopped)")
        k0, k1 = (int(k) for k in self._done_np)
        if k0 != k1 or not 1 <= k0 <= n_steps:
            raise RuntimeError(f"the two CPU threads made {k0} and {k1} steps (asked for {n_steps})")
        return k0

    def _recorded(self, name: str, kernel, inputs, key, off: int, cnt: int, off_index: int = 0):
        """A recorded launch of ``kernel`` (recorded once per ``key``, replayed with the step
        index its State holds: cheap on the CPU) over balls ``off`` .. ``off + cnt - 1``
        (``off``: its argument at ``off_index``)."""
        rec = self._launches.get(key)
        if rec is None:
            cmd = wp.launch(kernel, dim=cnt, device=self.device, record_cmd=True, inputs=inputs)
            rec = self._launches[key] = [cmd, off, cnt]
        elif rec[1:] != [off, cnt]:  # the two threads' split moved
            rec[0].set_dim(cnt)
            rec[0].set_param_at_index(off_index, off)
            rec[1:] = [off, cnt]
        rec[0].launch()
        self.launch_counts[name] += 1

    def _host_launch(self, name: str, kernel, inputs, key, off: int, cnt: int, off_index: int = 0,
                     capture: bool = False):
        """A launch the host makes outside the steps (a rebuild's): recorded and replayed on the
        CPU (``_recorded``: packing a launch's struct arguments costs more than a small mill's
        whole rebuild), a plain launch elsewhere; counted in ``launch_counts``, except in the
        device loop's capture (``capture``), which counts its rebuilds itself."""
        if self.device.is_cpu and not capture:
            self._recorded(name, kernel, inputs, key, off, cnt, off_index)
            return
        wp.launch(kernel, dim=cnt, device=self.device, inputs=inputs)
        if not capture:
            self.launch_counts[name] += 1

    def _step_launch(self, lst: int, off: int, cnt: int, slot: int):
        """The step kernel from the current State to the other, with list ``lst``."""
        self._recorded("step", self.k_step, self._step_inputs(lst, off, slot, self.state, self.state_next),
                       ("step", id(self.state), lst, slot), off, cnt)

    def _pair_launch(self, lst: int, off: int, cnt: int, slot: int):
        """The half list's pair pass over the current State, with list ``lst``."""
        self._recorded("pairs", self.k_pairs, self._pair_inputs(lst, off, slot, self.state),
                       ("pairs", id(self.state), lst, slot), off, cnt)

    def _rows_launch(self, lst: int):
        """The row pass (``pair_list="lanes"``) over the active balls, from the current State."""
        self._recorded("rows", self.k_rows, self._rows_inputs(lst, self.state), ("rows", id(self.state), lst),
                       0, self.features.row_lanes * self.n_active)

    def _liner_launch(self, lst: int):
        """The liner pass (``Features.liner_pass``) over the active balls, from the current State."""
        self._recorded("liner", self.k_liner, self._liner_inputs(lst, self.state), ("liner", id(self.state), lst),
                       0, self.n_active)

    def _liner_inputs(self, lst, s_in):
        return [0, 0, self.dmodel, s_in, self.lists[lst], self.walls, self.acc, self.sums]

    def _rows_inputs(self, lst, s_in):
        return [0, 0, self.dmodel, s_in, self.lists[lst], self.acc, self.sums]

    def _step_inputs(self, lst, off, slot, s_in, s_out):
        return [off, slot, self.float_t(self.trigger), self.dmodel, s_in, self.lists[lst], self.walls,
                self.acc, s_out, self.sums]

    def _pair_inputs(self, lst, off, slot, s_in):
        return [off, self.pair_order, slot, self.dmodel, s_in, self.lists[lst], self.acc, self.sums]

    def _loop_body(self, a, b):
        """One iteration of the device loop: ``loop_steps`` steps, from State ``a`` to ``b`` and
        back in turn, then the look at the flags (``kernels/loop.py``)."""
        for _ in range(self.loop_steps // 2):
            self._launch_step(a, b)
            self._launch_step(b, a)
        ev_limit = self.acc.ev_buf.shape[1] - self.event_log.margin if self.features.events else 2**31 - 1
        wp.launch(make_loop_check(), dim=1, device=self.device,
                  inputs=[self._flags, ev_limit, int(self.rebuild_in_loop)])
        if self.rebuild_in_loop:
            wp.capture_if(self._flags[LOOP_REBUILD:FLAG_WORDS], on_true=self._loop_rebuild, x=a.x)

    def _loop_rebuild(self, x):
        """The device loop's rebuild of the Verlet list from positions ``x`` (``kernels/loop.py``):
        the hash grid, the rows built into the other list from the current one (histories
        carried, as ``build_neighbors``), then copied back when none overflowed."""
        dev = self.device
        cur, new = self.lists[self.nlist], self.lists[1 - self.nlist]
        n = self.n_active
        self._hash_grid(x, capture=True)
        self._grid_rows(x, cur, new, 0, n, capture=True)
        list_max, list_commit = make_list_commit(self.features)
        wp.launch(list_max, dim=n, device=dev, inputs=[new, self._flags])
        wp.launch(list_commit, dim=n, device=dev, inputs=[new, cur, self._flags])
        wp.launch(make_rebuild_done(), dim=1, device=dev, inputs=[self._flags, self.nbr_cap])

    def _loop_run(self, iterations: int):
        """Queue up to ``iterations`` iterations of the device loop (``loop_steps`` steps each),
        from the current State (it is the current one again after each); the iterations made
        are in ``flags[LOOP_DONE]`` once the host has looked at the flags (``_check_flags``).
        A GPU replays the loop as one graph (captured once per State, list and iteration
        length, the condition evaluated on the device); the CPU runs the same body with the
        condition read on the host."""
        ctl = self._flags[LOOP_GO:FLAG_WORDS]
        start = (1, iterations) + (0,) * (LOOP_CONTROL - 2)
        if self.device.is_cpu:
            ctl.numpy()[:] = start
            wp.capture_while(ctl, self._loop_body, a=self.state, b=self.state_next)
            return
        self._loop_host.numpy()[:] = start
        wp.copy(ctl, self._loop_host)
        key = ("loop", id(self.state), self.nlist, self.loop_steps)
        g = self._graphs.get(key)
        if g is not None:
            wp.capture_launch(g)
            self.graph_replays += 1
            return
        while self._loop_graphs:
            try:
                with streams.capture_guard(self.device), wp.ScopedCapture(device=self.device) as cap:
                    wp.capture_while(ctl, self._loop_body, a=self.state, b=self.state_next)
                wp.capture_launch(cap.graph)  # its first launch instantiates it: a failure there is the capture's
                self._graphs[key] = cap.graph
                self.graph_replays += 1
                return
            except Exception as e:  # noqa: BLE001  (a driver without conditional graph nodes)
                if self.rebuild_in_loop:  # first without the rebuild branch (the host rebuilds)
                    what, self.rebuild_in_loop = "the loop's own rebuild is off (the host rebuilds)", False
                else:
                    what, self._loop_graphs = "its condition is read on the host each iteration", False
                warnings.warn(f"capture of the device loop failed on {self.device} ({type(e).__name__}: {e}); "
                              f"{what}", RuntimeWarning, stacklevel=4)
        wp.capture_while(ctl, self._loop_body, a=self.state, b=self.state_next)

    def _overlap_now(self, overlap):
        """Run ``step``'s ``overlap`` now when the device has work queued (a GPU) and return None;
        on the CPU keep it for the end of the call."""
        if overlap is not None and not self.device.is_cpu:
            overlap()
            return None
        return overlap

    def _loop_steps(self, n_steps: int, overlap=None):
        """``step`` with the device loop: iterations of ``loop_steps`` steps on the device, the
        host's look at the flags (a rebuild, slot growth, a drain) whenever the loop stops; the
        first iteration (which loads the kernels before a capture) and the steps short of a
        last one are launched plainly, the flags looked at after them."""
        done = 0
        while done < n_steps:
            iterations = (n_steps - done) // self.loop_steps
            looped = bool(iterations and self.launch_counts["step"])
            if looped:
                self._loop_run(iterations)
                overlap = self._overlap_now(overlap)  # while the device loops
                self._check_flags()  # waits for the loop; its flags copy holds the pairs made
                ctl = self._flags.numpy() if self.device.is_cpu else self._flags_np
                k = self.loop_steps * int(ctl[LOOP_DONE])
                self.graph_steps += k if not self.device.is_cpu else 0
                self.loop_stops += 1
                made = int(ctl[LOOP_REBUILDS])
                self.n_rebuilds += made
                self.loop_rebuilds += made
                for name in ("grid_points", "hash_grid_build", "build_list_grid", "list_commit"):
                    self.launch_counts[name] += made
            else:
                k = min(self.loop_steps, n_steps - done)
                a, b = self.state, self.state_next
                for _ in range(k):
                    self._launch_step(a, b)
                    a, b = b, a
                if k % 2:
                    self.state, self.state_next = self.state_next, self.state
            for name, kern in (("step", self.k_step), ("rows", self.k_rows), ("pairs", self.k_pairs),
                               ("liner", self.k_liner)):
                if kern is not None:
                    self.launch_counts[name] += k
            done += k
            self.step_index += k
            if not looped:
                self._check_flags()
        if overlap is not None:
            overlap()

    def _launch_step(self, s_in, s_out):
        """The launches of one step from State ``s_in`` to ``s_out`` over the active balls (the
        row or pair pass, the liner pass, then the step kernel), as the graphs and the device loop
        record them."""
        n = self.n_active
        blocks = self.launch_blocks
        if self.k_rows is not None:
            wp.launch(self.k_rows, dim=self.features.row_lanes * n, device=self.device,
                      block_dim=blocks.get("rows", self.block_dim), inputs=self._rows_inputs(self.nlist, s_in))
        if self.k_pairs is not None:
            wp.launch(self.k_pairs, dim=n, device=self.device, block_dim=blocks.get("pairs", self.block_dim),
                      inputs=self._pair_inputs(self.nlist, 0, 0, s_in))
        if self.k_liner is not None:
            wp.launch(self.k_liner, dim=n, device=self.device, block_dim=blocks.get("liner", self.block_dim),
                      inputs=self._liner_inputs(self.nlist, s_in))
        wp.launch(self.k_step, dim=n, device=self.device, block_dim=blocks.get("step", self.block_dim),
                  inputs=self._step_inputs(self.nlist, 0, 0, s_in, s_out))

    def _graph(self, n_steps: int):
        """The graph of ``n_steps`` steps from the current State with the current list,
        captured once per (State, list, length): the chunks between samples and flag checks
        repeat a few lengths, so almost every step runs in a graph."""
        key = (id(self.state), self.nlist, n_steps)
        g = self._graphs.get(key)
        if g is None:
            a, b = self.state, self.state_next
            try:
                with streams.capture_guard(self.device), wp.ScopedCapture(device=self.device) as cap:
                    for _ in range(n_steps):
                        self._launch_step(a, b)
                        a, b = b, a
            except Exception as e:  # noqa: BLE001  (a device or driver without graph capture)
                warnings.warn(f"graph capture failed on {self.device} ({type(e).__name__}: {e}); stepping launch by "
                              "launch (graphs=False)", RuntimeWarning, stacklevel=3)
                self.graphs = False
                return None
            g = self._graphs[key] = cap.graph
        return g
